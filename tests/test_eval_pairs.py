"""The double-fault matrix (mjx_quad/evaluate/pairs.py, `eval.py --double`).

Counts by hand: 12 joints, 3 per leg; pairs of joints on different legs = (12 * 9) / 2 = 54, x 2 x 2
kinds = 216. Leg pairs: front (FR, FL) 1, rear (RR, RL) 1, side 2, diagonal 2; each leg pair holds
3 x 3 = 9 joint pairs, so a relation has 9 x 4 kind combinations x its leg pairs conditions:
front 36, rear 36, side 72, diagonal 72; kinds: free+free = locked+locked = 54, free+locked = 108.
"""
from __future__ import annotations

import collections
import contextlib
import io
import json
import os

import jax
import numpy as np
import pytest

from mjx_quad.evaluate import pairs as eval_pairs
from mjx_quad.sim import faults, robot
from eval_fixtures import SHIPPED, load_eval_cli, make_fixture_policy, policy_dir

DT = 0.025


@pytest.fixture(scope="module")
def eval_policy_dir(tmp_path_factory) -> str:
  return policy_dir(str(tmp_path_factory.mktemp("pairs_policy")))


def test_pair_conditions_counted_by_hand():
  conds = eval_pairs.pair_conditions()
  assert len(conds) == 216 and len(set(conds)) == 216
  rel = collections.Counter(eval_pairs.pair_class(c).split(":")[0] for c in conds)
  kinds = collections.Counter(eval_pairs.pair_class(c).split(":")[1] for c in conds)
  assert rel == {"front": 36, "rear": 36, "side": 72, "diagonal": 72}
  assert kinds == {"free+free": 54, "free+locked": 108, "locked+locked": 54}
  assert eval_pairs.pair_class((robot.joint_index("FR_knee"), "locked", robot.joint_index("RL_hip"), "free")) \
      == "diagonal:free+locked"
  assert eval_pairs.pair_class((robot.joint_index("FL_abd"), "free", robot.joint_index("RL_knee"), "free")) \
      == "side:free+free"
  for c in conds:
    a, ka, b, kb = c
    assert a < b and robot.JOINT_NAMES[a][:2] != robot.JOINT_NAMES[b][:2]
    f = faults.parse(eval_pairs.pair_spec(c))  # the spec names exactly this double fault
    assert np.flatnonzero(np.asarray(f.free) | np.asarray(f.locked)).tolist() == [a, b]
    assert bool(np.asarray(f.free)[a]) == (ka == "free") and bool(np.asarray(f.locked)[b]) == (kb == "locked")


def test_pair_faults_layout_and_onsets():
  conds = eval_pairs.pair_conditions()[:3]
  on = eval_pairs.pair_onsets((1.0, 3.0), seed=2, episodes=4)
  assert on.shape == (4, 2) and np.all((on >= 1.0) & (on <= 3.0)) and on[:, 0].tolist() != on[:, 1].tolist()
  assert np.array_equal(on, eval_pairs.pair_onsets((1.0, 3.0), seed=2, episodes=4))
  assert np.all(eval_pairs.pair_onsets(0.5, seed=2, episodes=3) == np.float32(0.5))
  f = eval_pairs.pair_faults(conds, on)
  assert f.free.shape == (16, 12)
  assert not f.free[:4].any() and not f.locked[:4].any() and np.isinf(f.onset_s[:4]).all()  # healthy first
  for s, (a, ka, b, kb) in enumerate(conds, start=1):
    for e in range(4):
      r = s * 4 + e
      failed = np.flatnonzero(f.free[r] | f.locked[r]).tolist()
      assert failed == [a, b]
      assert f.free[r, a] == (ka == "free") and f.locked[r, b] == (kb == "locked")
      assert f.onset_s[r, a] == on[e, 0] and f.onset_s[r, b] == on[e, 1]
      assert np.isinf(np.delete(f.onset_s[r], [a, b])).all()


@pytest.mark.parametrize("args", [["--double"], ["--scenario", "seed-sim", "--double"], ["--matrix", "--double"]])
def test_double_cli_refuses_an_onset_past_the_episode_before_any_run(eval_policy_dir, tmp_path, capsys, args):
  out = tmp_path / "never"
  rc = load_eval_cli().main(["--policy", eval_policy_dir, *args, "--onset", "20", "--out", str(out)])
  err = capsys.readouterr().err.strip().splitlines()
  assert rc == 2 and err[-1].startswith("error: ") and "--onset 20" in err[-1], err
  assert not out.exists()  # refused before anything was rolled out or written


def _double_cli(policy: str, out: str, backend: str) -> dict:
  """`eval.py --double` on `backend`, 216 pairs x 1 start, 1 s, onsets in [0.1, 0.4] s: its
  double.json, stdout and run_double_matrix's result (trajectories included)."""
  seen, buf = {}, io.StringIO()
  real = eval_pairs.run_double_matrix
  with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(buf):
    mp.setattr(eval_pairs, "run_double_matrix", lambda *a, **k: seen.setdefault("res", real(*a, **k)))
    rc = load_eval_cli().main(["--policy", policy, "--double", "--backend", backend, "--episodes", "1",
                               "--duration", "1", "--onset", "0.1..0.4", "--out", out])
  assert rc == 0
  with open(os.path.join(out, "double.json")) as f:
    return {"m": json.load(f), "stdout": buf.getvalue(), "res": seen["res"]}


@pytest.fixture(scope="module")
def native_double(eval_policy_dir, tmp_path_factory) -> dict:
  return _double_cli(eval_policy_dir, str(tmp_path_factory.mktemp("double_native")), "mujoco")


@pytest.fixture(scope="module")
def mjx_double(eval_policy_dir, tmp_path_factory) -> dict:
  return _double_cli(eval_policy_dir, str(tmp_path_factory.mktemp("double_mjx")), "mjx")


def _check_double_json(m: dict, stdout: str, backend: str) -> None:
  """double.json's pairs and classes, recounted by hand (the module docstring's counts)."""
  expect = {f"{r}:{k}" for r in ("front", "rear", "side", "diagonal")
            for k in ("free+free", "free+locked", "locked+locked")}
  assert len(m["pairs"]) == 216 and set(m["classes"]) == expect and m["episodes"] == 1
  assert m["backend"] == backend and m["steps"] == 40 and np.asarray(m["onsets_s"]).shape == (1, 2)
  assert "FR_knee:free,RL_hip:locked" in m["pairs"]
  sizes = {"front": 36, "rear": 36, "side": 72, "diagonal": 72}
  for name, c in m["classes"].items():
    rows = [r for r in m["pairs"].values() if r["pair_class"] == name]
    rel, kinds = name.split(":")
    assert len(rows) == sizes[rel] // (4 if kinds != "free+locked" else 2)  # ff, ll: 1/4; fl: 1/2
    assert c["conditions"] == len(rows) and c["episodes"] == len(rows)
    assert c["success_rate"] == pytest.approx(np.mean([r["success_rate"] for r in rows]))
    assert c["worst_success_rate"] == min(r["success_rate"] for r in rows)
  assert m["success_rate"] == pytest.approx(np.mean([r["success_rate"] for r in m["pairs"].values()]))
  assert "diagonal" in stdout and "locked+locked" in stdout and f"backend {backend}" in stdout


def test_eval_cli_double_native(native_double):
  """--double --backend mujoco: double.json with every pair and pair class, as MJX writes it."""
  _check_double_json(native_double["m"], native_double["stdout"], "mujoco")
  assert native_double["res"]["traj"]["qpos"].shape[:2] == (217, 41)


def test_native_double_fault_cuts_exactly_the_two_joints_torque(tmp_path):
  """Native MuJoCo under two faults at once (free + locked, onsets 0.1 s and 0.3 s): the motor
  torque of exactly those two joints is 0 from each one's onset on, and not before; every other
  joint's is not 0 (the PD acts on it)."""
  from mjx_quad import evaluate as ev
  lp = ev.load(make_fixture_policy(str(tmp_path / "p")))
  a, b = robot.joint_index("FL_hip"), robot.joint_index("RR_knee")
  conds = [(a, "free", b, "locked"), (a, "locked", b, "free")]
  on = np.array([[0.1, 0.3]], np.float32)  # joint a at 0.1 s, joint b at 0.3 s
  nr = ev.NativeRobot(lp)
  tr = ev.rollout_native(lp, np.tile(np.asarray(jax.random.PRNGKey(3)), (3, 1)),
                        eval_pairs.pair_faults(conds, on), 20, init_noise=0.02, native=nr, record=("torque",))
  tau = tr["torque"]  # [robot, physics step, joint]
  t = np.arange(tau.shape[1]) * nr.physics_dt  # each physics step's start time
  assert tau.shape == (3, 20 * nr.substeps, 12)
  assert np.all(tau[0] != 0.0)  # healthy: every joint driven at every step
  for r in (1, 2):
    for j, t_on in ((a, 0.1), (b, 0.3)):
      assert np.all(tau[r, t >= t_on + 1e-6, j] == 0.0), (r, j)
      assert np.all(tau[r, t < t_on - nr.physics_dt, j] != 0.0), (r, j)
    others = np.delete(np.arange(12), [a, b])
    assert np.all(tau[r][:, others] != 0.0), r


@pytest.mark.slow
def test_native_and_mjx_double_matrices_agree(native_double, mjx_double, eval_policy_dir):
  """The same double.json from both backends (keys, pairs, classes), the same falls pair by pair
  (the shipped gait loses its footing under some pairs within 1 s: 12 of 216 on both, at the same
  control step, when written) and the same speeds as far as float32 vs float64 contact dynamics
  allow: most pairs within 2 mm/s, a few (two locks) drifting ~5 % apart over 1 s, more in some
  runs than others (test_eval.py's BOUNDS: the backends diverge with each contact event)."""
  n, x = native_double["m"], mjx_double["m"]
  assert set(n) == set(x) and set(n["pairs"]) == set(x["pairs"]) and n["onsets_s"] == x["onsets_s"]
  assert all(set(n["pairs"][k]) == set(x["pairs"][k]) for k in n["pairs"])
  assert all(set(n["classes"][k]) == set(x["classes"][k]) for k in n["classes"])
  keys = list(x["pairs"])
  fell_n = np.array([n["pairs"][k]["success_rate"] == 0.0 for k in keys])
  fell_x = np.array([x["pairs"][k]["success_rate"] == 0.0 for k in keys])
  assert (fell_n != fell_x).sum() <= 2, [k for k, a, b in zip(keys, fell_n, fell_x) if a != b]
  if os.path.realpath(eval_policy_dir) == os.path.realpath(SHIPPED):
    assert fell_x.sum() >= 3  # the comparison covers falls
  for k in (k for k, a, b in zip(keys, fell_n, fell_x) if a and b):
    assert abs(n["pairs"][k]["mean_time_to_fall_s"] - x["pairs"][k]["mean_time_to_fall_s"]) <= 4 * DT + 1e-9, k
  dv = np.array([abs(n["pairs"][k]["mean_speed_mps"] - x["pairs"][k]["mean_speed_mps"]) for k in keys])
  assert np.median(dv) < 1e-3 and np.mean(dv < 2e-3) >= 0.9 and dv.max() < 0.1, (np.median(dv), dv.max())
  assert abs(n["healthy"]["mean_speed_mps"] - x["healthy"]["mean_speed_mps"]) < 1e-3


@pytest.mark.slow
def test_eval_cli_double_matrix(mjx_double):
  """MJX: files, class sums by hand, and the physics of pairing (each faulty robot moves exactly
  like its start's healthy robot until the earlier onset, and differently after)."""
  m = mjx_double["m"]
  _check_double_json(m, mjx_double["stdout"], "mjx")

  traj, on = mjx_double["res"]["traj"], np.asarray(m["onsets_s"])[0]
  k0 = int(np.floor(on.min() / DT))  # samples 0..k0 lie at or before the earlier onset
  q = traj["qpos"]
  assert q.shape[0] == 217
  np.testing.assert_allclose(q[1:, : k0 + 1], np.broadcast_to(q[:1, : k0 + 1], q[1:, : k0 + 1].shape), atol=1e-6)
  after = np.abs(q[1:, -1] - q[:1, -1]).max(axis=-1)
  assert np.all(after > 1e-5), np.flatnonzero(after <= 1e-5)
