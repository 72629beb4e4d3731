"""Which faults the robots train on, steered by the gait eval: balanced sampling and a curriculum.

Both act on a `--fault random` run through the condition weights and the onset scale that every
robot carries across its resets (`AutoReset(mix=True)`, `faults.sample(weights, onset_scale)`).
After each gait eval (the 25-case matrix, `gait_eval.cases_for`; a run with two-joint faults
evaluates double faults after those 25, which do not steer the mix), `update` turns one learner's
per-case success into its next mix; the trainer writes it into the learner's robots
(`Trainer.set_fault_mix`), between iterations, so no host sync enters the iteration.

  fault share   the share of robots that lose a joint: 1 - healthy_prob; with the curriculum it
                starts at CURRICULUM_START_SHARE and rises linearly with the level to 1 - healthy_prob
  onset scale   onsets are drawn in [lo, lo + scale (hi - lo)]: 1; with the curriculum = the level
                (from every onset at lo, the start of the range, to onsets anywhere in it)
  level         the curriculum's progress in [0, 1]: the mean success over the fault cases of the
                latest eval, never decreasing (stored as the robots' onset scale, and in every
                checkpoint's meta: a resumed run goes on with the saved weights and level)
  balance B     the faulty robots' conditions: (1 - B) x the sampler's own shares +
                B x the shares weighted by each condition's failure rate (1 - success + FLOOR),
                so the conditions the policy fails more often get a larger share; B = 0: off
"""
from __future__ import annotations

from typing import Tuple

import numpy as np

from mjx_quad.sim import faults
from mjx_quad.config import FaultConfig

CURRICULUM_START_SHARE = 0.5
FLOOR = 0.05  # failure-rate floor: a mastered condition keeps a small share


def fault_share(cfg: FaultConfig, curriculum: bool, level: float) -> float:
  end = 1.0 - cfg.healthy_prob
  if not curriculum:
    return end
  start = min(CURRICULUM_START_SHARE, end)
  return float(start + (end - start) * np.clip(level, 0.0, 1.0))


def weights(cfg: FaultConfig, success: np.ndarray, balance: float, share: float) -> np.ndarray:
  """[NUM_CONDITIONS] weights (summing to 1): healthy 1 - share, the faults `share` split as the
  module docstring says. success: per condition (faults.condition_names order), or None."""
  prior = faults.prior_weights(cfg).astype(np.float64)
  pf = prior[1:] / prior[1:].sum()
  if success is not None and balance > 0:
    fail = (1.0 - np.clip(np.asarray(success, np.float64)[1:], 0.0, 1.0) + FLOOR) * pf
    pf = (1.0 - balance) * pf + balance * fail / fail.sum()
  return np.concatenate([[1.0 - share], share * pf]).astype(np.float32)


def matrix_success(success: np.ndarray) -> np.ndarray:
  """The single-fault matrix's part of an eval's per-case success: its first NUM_CONDITIONS
  (faults.condition_names order); double-fault cases after them are left out."""
  success = np.asarray(success, np.float64)
  if success.ndim != 1 or success.shape[0] < faults.NUM_CONDITIONS:
    raise ValueError(f"fault mix needs the {faults.NUM_CONDITIONS}-case matrix eval, got {success.shape}")
  return success[:faults.NUM_CONDITIONS]


def update(cfg: FaultConfig, balance: float, curriculum: bool, success: np.ndarray,
           level: float) -> Tuple[np.ndarray, float, float]:
  """One learner's next (weights, onset_scale, level) from its eval's per-case success
  (the matrix's NUM_CONDITIONS first, faults.condition_names order: `matrix_success`) and its
  current level."""
  success = matrix_success(success)
  if curriculum:
    level = max(float(level), float(np.mean(success[1:])))
  onset_scale = level if curriculum else 1.0
  return weights(cfg, success, balance, fault_share(cfg, curriculum, level)), onset_scale, level


def initial(cfg: FaultConfig, balance: float, curriculum: bool) -> Tuple[np.ndarray, float]:
  """(weights, onset_scale) before the first eval."""
  return weights(cfg, None, balance, fault_share(cfg, curriculum, 0.0)), (0.0 if curriculum else 1.0)
