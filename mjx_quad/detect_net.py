"""The fault detector's classifier: a small MLP over `detect_features` windows (numpy inference).

Per joint and control step it maps the last 200 ms of evidence features to three logits
(healthy, free, locked); the detector alarms on the log-odds logit[kind] - logit[healthy]
(`Detector`, thresholds in the weights file). Trained by benchmarks/train_detector.py on rollouts of
policies/random_faults (seeds 1 and 4, not the test seed 2); the weights live in
mjx_quad/detector_weights.npz (plain arrays, loaded with allow_pickle=False).
"""
from __future__ import annotations

import functools
import os
from typing import Dict

import numpy as np

WEIGHTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "detector_weights.npz")
CLASSES = ("healthy", "free", "locked")


@functools.lru_cache(maxsize=4)
def load(path: str = WEIGHTS) -> Dict[str, np.ndarray]:
  """{mean, std, w0, b0, w1, b1, ..., threshold [2] (free, locked), ...} of a weights file."""
  with np.load(path, allow_pickle=False) as d:
    return {k: np.array(d[k]) for k in d.files}


def n_layers(params: Dict[str, np.ndarray]) -> int:
  return sum(1 for k in params if k.startswith("w"))


def logits(params: Dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
  """[..., N_INPUT] -> [..., 3] logits (relu hidden layers)."""
  h = (np.asarray(x, np.float32) - params["mean"]) / params["std"]
  n = n_layers(params)
  for i in range(n):
    h = h @ params[f"w{i}"] + params[f"b{i}"]
    if i < n - 1:
      h = np.maximum(h, 0.0)
  return h


def log_odds(params: Dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
  """[..., N_INPUT] -> [..., 2]: logit(free) - logit(healthy), logit(locked) - logit(healthy)."""
  z = logits(params, x)
  return z[..., 1:] - z[..., :1]
