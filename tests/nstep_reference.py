"""The n-step reference the replay and trainer tests check against: a made-up experience stream and
the n-step return walked by hand along one robot's own history (no ring arithmetic)."""
from __future__ import annotations

import numpy as np


def history(num_robots: int, num_steps: int, seed: int = 0):
  """reward [T, N] (random), terminated / truncated [T, N]: falls and time limits at random steps."""
  rng = np.random.default_rng(seed)
  reward = rng.normal(size=(num_steps, num_robots)).astype(np.float32)
  end = rng.random((num_steps, num_robots))
  term = (end < 0.15).astype(np.float32)
  trunc = ((end >= 0.15) & (end < 0.25)).astype(np.float32)
  return reward, term, trunc


def nstep_return(reward, term, trunc, robot: int, t: int, n: int, gamma: float):
  """(sum_{j<k} gamma^j r[t + j], k): k = n, or fewer when a fall or time limit ends the episode
  first (that step is the last one summed)."""
  total, k = 0.0, 0
  while k < n:
    total += gamma ** k * reward[t + k, robot]
    k += 1
    if term[t + k - 1, robot] or trunc[t + k - 1, robot]:
      break
  return total, k
