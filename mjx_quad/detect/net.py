"""The fault detector's classifier: a small MLP over `detect_features` windows (numpy inference).

Per joint and control step it maps the last 200 ms of evidence features to three logits
(healthy, free, locked); the detector alarms on the log-odds logit[kind] - logit[healthy]
(`Detector`, thresholds in the weights file). Trained by benchmarks/train_detector.py on rollouts of
policies/random_faults (seeds 1, 4, 6; not the test seed 2); an ensemble of 3; the weights live in
mjx_quad/detect/detector_weights.npz (plain arrays, loaded with allow_pickle=False).
"""
from __future__ import annotations

import functools
import os
import zipfile
from typing import Dict, List, Sequence

import numpy as np

WEIGHTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "detector_weights.npz")
CLASSES = ("healthy", "free", "locked")


@functools.lru_cache(maxsize=4)
def load(path: str = WEIGHTS) -> Dict[str, np.ndarray]:
  """{mean, std, w0, b0, w1, b1, ..., threshold [2] (free, locked), ...} of a weights file.
  A missing, unreadable or incomplete file is a ValueError naming it."""
  try:
    with np.load(path, allow_pickle=False) as d:
      params = {k: np.array(d[k]) for k in d.files}
  except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
    why = "not an npz of plain arrays" if "pickle" in str(e) else f"{type(e).__name__}: {e}"
    raise ValueError(f"detector weights {path!r} cannot be read: {why}") from None
  if "threshold" not in params or not members(params):
    raise ValueError(f"detector weights {path!r} have no classifier (keys w0.. or m0_w0..) and threshold")
  return params


def save(path: str, params: Dict[str, np.ndarray]) -> None:
  """Writes a weights file atomically (a temp sibling, then a rename) and drops `load`'s cache."""
  tmp = path + ".tmp.npz"  # np.savez appends .npz to names without it
  np.savez(tmp, **params)
  os.replace(tmp, path)
  load.cache_clear()


def members(params: Dict[str, np.ndarray]) -> List[Dict[str, np.ndarray]]:
  """The MLPs of a weights file: one ({mean, std, w0, b0, ...}) or an ensemble (keys prefixed
  m0_, m1_, ...)."""
  if "w0" in params:
    return [params]
  out, i = [], 0
  while f"m{i}_w0" in params:
    pre = f"m{i}_"
    out.append({k[len(pre):]: v for k, v in params.items() if k.startswith(pre)})
    i += 1
  return out


def ensemble(models: Sequence[Dict[str, np.ndarray]], threshold) -> Dict[str, np.ndarray]:
  """One weights dict of several MLPs (their logits are averaged) and the thresholds."""
  out = {f"m{i}_{k}": v for i, m in enumerate(models) for k, v in m.items() if k != "threshold"}
  return dict(out, threshold=np.asarray(threshold, np.float32))


def _mlp(m: Dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
  h = (np.asarray(x, np.float32) - m["mean"]) / m["std"]
  n = sum(1 for k in m if k.startswith("w"))
  for i in range(n):
    h = h @ m[f"w{i}"] + m[f"b{i}"]
    if i < n - 1:
      h = np.maximum(h, 0.0)
  return h


def logits(params: Dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
  """[..., N_INPUT] -> [..., 3] logits (relu hidden layers; the mean over an ensemble)."""
  ms = members(params)
  return sum(_mlp(m, x) for m in ms) / len(ms)


def log_odds(params: Dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
  """[..., N_INPUT] -> [..., 2]: logit(free) - logit(healthy), logit(locked) - logit(healthy)."""
  z = logits(params, x)
  return z[..., 1:] - z[..., :1]
