"""The `random` fault sampler against its configured shares: a statistical test, fixed seed.

20000 robots drawn in one jitted vmap of `faults.sample` (CPU, no MJX). Every share is checked
within 4 binomial standard deviations of its configured value:
  * single faults (max_joints 1): each of the 25 conditions (healthy, 12 joints x free/locked)
    with its share: healthy_prob, (1 - healthy_prob) / 12 x (locked_prob | 1 - locked_prob);
  * double faults (max_joints 2): the two joints always on different legs (FR FL RR RL =
    joints 0-2, 3-5, 6-8, 9-11), the number of joints uniform in 1..2, every one of the 54
    cross-leg pairs equally likely, onsets inside onset_range_s, uniform, and independent
    per joint, the kind of each joint independent (locked_prob each).
"""
from __future__ import annotations

import itertools
import math

import jax
import numpy as np
import pytest

from mjx_quad.sim import faults
from mjx_quad.config import FaultConfig

N = 20000
SEED = 20240610
LEG = np.arange(12) // 3  # written out by hand: FR 0-2, FL 3-5, RR 6-8, RL 9-11
HEALTHY, LOCKED = 0.2, 0.3
ONSET = (0.5, 5.0)


def _draw(cfg: FaultConfig, n: int = N, seed: int = SEED):
  keys = jax.random.split(jax.random.PRNGKey(seed), n)
  fs = jax.jit(jax.vmap(lambda k: faults.sample(faults.parse_spec("random"), cfg, k)))(keys)
  return {k: np.asarray(getattr(fs, k)) for k in ("free", "locked", "onset_s", "lock_angle")}


def _assert_share(count: int, total: int, p: float, what: str) -> float:
  """count / total within 4 binomial sigma of p; returns the measured share."""
  share = count / total
  sig = math.sqrt(p * (1 - p) / total)
  assert abs(share - p) <= 4 * sig, f"{what}: share {share:.4f}, expected {p:.4f} +- {4 * sig:.4f} (4 sigma)"
  return share


@pytest.fixture(scope="module")
def single():
  return _draw(FaultConfig(healthy_prob=HEALTHY, locked_prob=LOCKED, onset_range_s=ONSET, max_joints=1))


@pytest.fixture(scope="module")
def double():
  return _draw(FaultConfig(healthy_prob=HEALTHY, locked_prob=LOCKED, onset_range_s=ONSET, max_joints=2),
               seed=SEED + 1)


def _common(st):
  failed = st["free"] | st["locked"]
  assert not (st["free"] & st["locked"]).any()  # one kind per joint
  assert np.all(np.isnan(st["lock_angle"]))  # locked at the angle at onset
  assert np.all(np.isinf(st["onset_s"][~failed]))
  on = st["onset_s"][failed]
  assert on.min() >= ONSET[0] and on.max() <= ONSET[1]
  return failed


def test_single_fault_25_conditions_with_their_shares(single):
  failed = _common(single)
  count = failed.sum(1)
  assert count.max() == 1
  _assert_share(int((count == 0).sum()), N, HEALTHY, "healthy")
  for j in range(12):
    for kind, p in (("free", 1 - LOCKED), ("locked", LOCKED)):
      _assert_share(int(single[kind][:, j].sum()), N, (1 - HEALTHY) / 12 * p, f"joint {j} {kind}")
  m = int(failed.sum())
  _assert_share(int(single["locked"].sum()), m, LOCKED, "locked among faulty")


def test_single_fault_onsets_uniform_in_range(single):
  failed = _common(single)
  on = single["onset_s"][failed]
  hist, _ = np.histogram(on, bins=10, range=ONSET)
  for b, c in enumerate(hist):
    _assert_share(int(c), on.size, 0.1, f"onset bin {b}")


def test_double_fault_joints_on_different_legs(double):
  failed = _common(double)
  count = failed.sum(1)
  assert count.max() == 2
  _assert_share(int((count == 0).sum()), N, HEALTHY, "healthy")
  faulty = count > 0
  _assert_share(int((count == 2).sum()), int(faulty.sum()), 0.5, "two joints among faulty")
  pairs = failed[count == 2]
  legs_hit = np.stack([np.bincount(LEG[np.flatnonzero(r)], minlength=4) for r in pairs])
  assert legs_hit.max() == 1, "two failed joints on one leg"
  # every cross-leg pair equally often (54 of them), every joint in 1/6 of the pairs
  idx = [tuple(np.flatnonzero(r)) for r in pairs]
  cross = [(a, b) for a, b in itertools.combinations(range(12), 2) if LEG[a] != LEG[b]]
  assert len(cross) == 54 and set(idx) <= set(cross)
  for pair in cross:
    _assert_share(idx.count(pair), len(idx), 1 / 54, f"pair {pair}")
  for j in range(12):
    _assert_share(int(pairs[:, j].sum()), len(pairs), 2 / 12, f"joint {j} in pairs")


def test_double_fault_onsets_and_kinds_independent_per_joint(double):
  failed = _common(double)
  two = failed.sum(1) == 2
  lo, hi = ONSET
  m = int(two.sum())
  # own onset per joint: the two differ, and are uncorrelated (joint order: lower index first)
  j_first = np.argmax(failed[two], axis=1)
  j_second = 11 - np.argmax(failed[two][:, ::-1], axis=1)
  o1 = double["onset_s"][two][np.arange(m), j_first]
  o2 = double["onset_s"][two][np.arange(m), j_second]
  assert np.all(o1 != o2)
  r = np.corrcoef(o1, o2)[0, 1]
  assert abs(r) < 4 / math.sqrt(m), f"onsets correlated: r = {r:.4f}"
  # |o1 - o2| of two independent uniforms on [lo, hi]: mean (hi - lo) / 3
  d = np.abs(o1 - o2) / (hi - lo)
  assert abs(d.mean() - 1 / 3) < 4 * math.sqrt(1 / 18 / m), d.mean()  # Var|U1-U2| = 1/18
  # kinds: each joint locks independently with locked_prob
  n_locked = double["locked"][two].sum(1)
  for k, p in ((0, (1 - LOCKED) ** 2), (1, 2 * LOCKED * (1 - LOCKED)), (2, LOCKED ** 2)):
    _assert_share(int((n_locked == k).sum()), m, p, f"{k} of 2 locked")


def test_eligible_joints_keep_different_legs():
  # FR_hip and FR_knee share a leg: a pair is always (one of them, RL_hip); first pick uniform
  cfg = FaultConfig(healthy_prob=0.0, max_joints=2, joints=("FR_hip", "FR_knee", "RL_hip"))
  st = _draw(cfg, n=6000, seed=SEED + 2)
  failed = st["free"] | st["locked"]
  allowed = np.zeros(12, bool)
  allowed[[1, 2, 10]] = True
  assert not failed[:, ~allowed].any()
  count = failed.sum(1)
  assert set(np.unique(count)) == {1, 2}
  assert not (failed[:, 1] & failed[:, 2]).any()
  assert failed[count == 2, 10].all()
  singles = failed[count == 1]
  for j in (1, 2, 10):
    _assert_share(int(singles[:, j].sum()), len(singles), 1 / 3, f"single joint {j}")
  # all eligible joints on one leg: one fault at most, whatever max_joints says
  st = _draw(FaultConfig(healthy_prob=0.0, max_joints=4, joints=("RR_abd", "RR_hip", "RR_knee")), n=500)
  assert ((st["free"] | st["locked"]).sum(1) == 1).all()


def test_four_joints_one_per_leg():
  st = _draw(FaultConfig(healthy_prob=0.0, max_joints=4), n=4000, seed=SEED + 3)
  failed = st["free"] | st["locked"]
  count = failed.sum(1)
  for c in (1, 2, 3, 4):
    _assert_share(int((count == c).sum()), len(count), 0.25, f"{c} joints")
  per_leg = np.stack([failed[:, LEG == g].sum(1) for g in range(4)], 1)
  assert per_leg.max() == 1


@pytest.mark.parametrize("bad", [0, 5, 12])
def test_max_joints_is_one_per_leg_at_most(bad):
  with pytest.raises(ValueError, match="max_joints"):
    FaultConfig(max_joints=bad)
