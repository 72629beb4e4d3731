"""The training gait eval follows a two-joint fault sampler (issue 54): `gait.cases_for` of a
'random' run with FaultConfig.max_joints >= 2 adds 24 double faults (2 pairs of each of the 12
pair classes, mjx_quad/evaluate/pairs.py) after the 25 single-fault cases; one with max_joints 1
keeps its 25 cases and numbers. No physics here: cases, fault masks, summaries and the stop.

The pair classes are re-derived here from the leg names alone: FR FL RR RL; two legs with the same
first letter are the front or the rear pair, with the same second letter a side, else a diagonal.
"""
from __future__ import annotations

import collections
import types

import jax
import numpy as np
import pytest

from mjx_quad.config import EnvConfig, FaultConfig, TD3Config, TrainConfig
from mjx_quad.evaluate import gait as gait_eval, matrix_specs
from mjx_quad.sim import faults, robot
from mjx_quad.train import fault_mix, run_log, stopping

ONSET = (0.5, 4.0)
DOUBLE = EnvConfig(fault="random", fault_sampler=FaultConfig(max_joints=2, onset_range_s=ONSET))
CLASSES = [f"{r}:{k}" for r in ("front", "rear", "side", "diagonal")
           for k in ("free+free", "free+locked", "locked+locked")]


def _relation(leg_a: str, leg_b: str) -> str:
  if leg_a[0] == leg_b[0]:
    return "front" if leg_a[0] == "F" else "rear"
  return "side" if leg_a[1] == leg_b[1] else "diagonal"


def _failed(spec: str):
  """[(joint, kind, onset)] of a deterministic spec, read from its FaultState."""
  f = faults.parse(spec)
  free, locked, on = (np.asarray(x) for x in (f.free, f.locked, f.onset_s))
  return [(j, "free" if free[j] else "locked", float(on[j])) for j in np.flatnonzero(free | locked)]


def _class(spec: str) -> str:
  (a, ka, _), (b, kb, _) = _failed(spec)
  legs = robot.JOINT_NAMES[a][:2], robot.JOINT_NAMES[b][:2]
  return f"{_relation(*legs)}:{'+'.join(sorted((ka, kb)))}"


def test_single_joint_runs_keep_their_25_cases():
  assert gait_eval.cases_for(EnvConfig(fault="random")) == matrix_specs()  # max_joints 1, the default
  # max_joints 2 with every eligible joint on one leg: the sampler fails one joint at most
  one_leg = FaultConfig(max_joints=2, joints=("RR_abd", "RR_hip", "RR_knee"))
  assert gait_eval.cases_for(EnvConfig(fault="random", fault_sampler=one_leg)) == matrix_specs()
  assert len(matrix_specs()) == 25


def test_single_joint_summary_and_line_unchanged():
  """A 25-case eval's summary: the same keys and numbers as before the pair classes (by hand)."""
  s = np.ones(25)
  s[[3, 7]] = [0.5, 0.75]
  m = {"success": s, "fell": 1 - s, "speed": np.full(25, 0.2), "drift": np.zeros(25),
       "com_dx": np.full(25, 0.004), "com_dy": np.full(25, 0.001)}
  out = gait_eval.summary(m, matrix_specs())
  assert set(out) == {"min_success", "mean_success", "mean_speed", "com_ratio", "com_dx_mm", "com_dy_mm"}
  assert out["min_success"] == 0.5 and out["mean_success"] == pytest.approx((23 + 1.25) / 25)
  assert out["com_ratio"] == pytest.approx(0.5) and out["com_dx_mm"] == pytest.approx(4.0)
  line = run_log.eval_line(1.0, [out], matrix_specs())
  assert "pairs" not in line and "single" not in line
  assert "pairs" not in run_log.eval_line(1.0, [out, out], matrix_specs())


@pytest.mark.parametrize("max_joints", [2, 3, 4])
def test_double_cases_cover_every_pair_class_twice(max_joints):
  cfg = FaultConfig(max_joints=max_joints, onset_range_s=ONSET)
  cases = gait_eval.cases_for(EnvConfig(fault="random", fault_sampler=cfg))
  assert cases[:25] == matrix_specs() and len(cases) == 25 + 2 * 12
  double = cases[25:]
  for spec in double:
    (a, _, ta), (b, _, tb) = _failed(spec)  # exactly two joints, on two legs, onsets in the range
    assert robot.JOINT_NAMES[a][:2] != robot.JOINT_NAMES[b][:2], spec
    assert ONSET[0] <= ta <= ONSET[1] and ONSET[0] <= tb <= ONSET[1], spec
  assert collections.Counter(_class(s) for s in double) == {c: 2 for c in CLASSES}
  assert [_class(s) for s in double] == [c for c in CLASSES for _ in range(2)]  # class order
  pairs = [tuple((j, k) for j, k, _ in _failed(s)) for s in double]
  assert len(set(pairs)) == 24  # two different pairs in each class
  onsets = np.array([[t for _, _, t in _failed(s)] for s in double])
  assert np.ptp(onsets) > 1.0 and len(np.unique(onsets)) > 40  # drawn, not one onset


def test_double_sample_is_fixed():
  a = gait_eval.cases_for(DOUBLE)
  assert a == gait_eval.cases_for(DOUBLE)  # every eval, every run: the same pairs and onsets
  # another onset range: the same pairs (their own random stream), other onsets
  other = gait_eval.cases_for(EnvConfig(fault="random", fault_sampler=FaultConfig(max_joints=2)))
  strip = lambda s: [(j, k) for j, k, _ in _failed(s)]  # noqa: E731
  assert [strip(s) for s in other[25:]] == [strip(s) for s in a[25:]]
  assert all(t == 0.0 for s in other[25:] for _, _, t in _failed(s))  # --random-onset 0 (the default)
  assert all("@" not in s for s in other[25:])
  # a range past the episode (0..12 s, 10 s episodes): onsets end 1 s before the episode does
  late = gait_eval.cases_for(EnvConfig(fault="random", fault_sampler=FaultConfig(max_joints=2,
                                                                                 onset_range_s=(0.0, 12.0))))
  assert max(t for s in late[25:] for _, _, t in _failed(s)) <= 9.0


def test_eval_batch_holds_the_double_faults():
  """GaitEval's inputs: (25 + 24) cases x E robots; each double case's robots fail exactly its two
  joints with its kinds and onsets, the single cases' one joint (or none)."""
  cases = gait_eval.cases_for(DOUBLE)
  stub = types.SimpleNamespace(config=DOUBLE)  # GaitEval reads the env's config only
  E = 3
  ge = gait_eval.GaitEval(stub, cases, episodes=E)
  f = ge.inputs.fault
  free, locked, on = (np.asarray(x) for x in (f.free, f.locked, f.onset_s))
  assert free.shape == (49 * E, 12) and ge.inputs.keys.shape == (49 * E, 2)
  for c, spec in enumerate(cases):
    rows = slice(c * E, (c + 1) * E)
    failed = free[rows] | locked[rows]
    want = np.zeros(12, bool)
    for j, k, t in _failed(spec):
      want[j] = True
      assert np.all((free if k == "free" else locked)[rows, j]) and np.all(on[rows, j] == np.float32(t))
    assert np.all(failed == want), spec
    assert failed[0].sum() == (2 if c >= 25 else 0 if c == 0 else 1)


def _m(success):
  n = len(success)
  return {"success": np.asarray(success, np.float64), "fell": np.zeros(n), "speed": np.full(n, 0.2),
          "drift": np.zeros(n), "com_dx": np.full(n, 0.001), "com_dy": np.full(n, 0.001)}


def test_summary_per_pair_class_and_the_stop():
  cases = gait_eval.cases_for(DOUBLE)
  s = np.ones(49)
  s[25] = 0.5       # double case 0: class 0 (front:free+free), its first pair
  s[25 + 13] = 0.0  # double case 13: class 13 // 2 = 6 (side:free+free), its second pair
  out = gait_eval.summary(_m(s), cases)
  by_class = collections.defaultdict(list)
  for spec, x in zip(cases[25:], s[25:]):
    by_class[_class(spec)].append(x)
  for name in CLASSES:
    assert out[f"double/{name}/success"] == pytest.approx(np.mean(by_class[name])), name
  assert out["double/front:free+free/success"] == 0.75 and out["double/side:free+free/success"] == 0.5
  assert out["double/min_success"] == 0.0 and out["double/mean_success"] == pytest.approx(22.5 / 24)
  assert out["single/min_success"] == 1.0 and out["single/mean_success"] == 1.0
  assert out["min_success"] == 0.0 and out["mean_success"] == pytest.approx(47.5 / 49)
  line = run_log.eval_line(1.0, [out], cases)
  assert "single min 100%" in line and "pairs min 0% mean 94%" in line
  assert "front 75/100/100" in line and "side 50/100/100" in line and "diagonal 100/100/100" in line
  assert "pairs mean per learner: 94% 94%" in run_log.eval_line(1.0, [out, out], cases)
  # the stop reads every case: healthy and single faults walking is not enough while a pair falls
  g = stopping.GaitStop(1, threshold=0.95, consecutive=1)
  g.update([out], 1.0, 1)
  assert not g.all_reached
  ok = gait_eval.summary(_m(np.ones(49)), cases)
  g.update([ok], 2.0, 2)
  assert g.all_reached and g.best[0]["wall_s"] == 2.0  # and the better eval is the best policy's


def test_fault_mix_reads_the_single_fault_matrix_alone():
  s = np.linspace(0.0, 1.0, 49)
  cfg = DOUBLE.fault_sampler
  w, scale, level = fault_mix.update(cfg, 0.5, True, s, level=0.1)
  w25, scale25, level25 = fault_mix.update(cfg, 0.5, True, s[:25], level=0.1)
  np.testing.assert_array_equal(w, w25)
  assert (scale, level) == (scale25, level25) and level == pytest.approx(np.mean(s[1:25]))
  with pytest.raises(ValueError, match="25"):
    fault_mix.update(cfg, 0.5, False, s[:24], 0.0)


def test_trainer_with_two_joint_faults_mixes_and_keeps_its_eval_shapes():
  """A --fault-balance / --curriculum run with --random-max-joints 2 builds (the mix reads the
  eval's first 25 cases); a confirming eval's inputs have the first eval's shapes (no recompile)."""
  from mjx_quad.train import trainer as training
  tr = training.Trainer(DOUBLE, TD3Config(actor_hidden=(16,), critic_hidden=(16,)),
                        TrainConfig(num_envs=4, batch_size=8, buffer_size=64, eval_episodes=2,
                                    fault_balance=0.5, curriculum=True))
  assert tr.gait.cases == gait_eval.cases_for(DOUBLE) and len(tr.gait.cases) == 49
  shapes = lambda x: jax.tree.map(lambda a: (a.shape, a.dtype), x)  # noqa: E731
  assert shapes(tr.eval_inputs(0)) == shapes(tr.eval_inputs(7))
  assert tr.eval_inputs(0).keys.shape == (49 * 2, 2)
