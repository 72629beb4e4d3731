"""Evaluation: metric helpers on synthetic paths, the eval.py CLI end to end, MJX vs native MuJoCo.

Compiled functions (each ~25-50 s on 2 CPU cores), shared through the evaluation module's
per-process caches:
  * the scenario rollout of 4 robots (2 episodes x faulty/healthy) over the policy's episode,
    used by `eval.py --episodes 2` AND by the MJX-vs-native comparison (same shape);
  * the matrix rollout of 25 robots (`--matrix --episodes 1`);
  * conftest's `jit_reset`/`jit_step` (4 robots) for the scripted (sinusoid) comparison.

MJX (float32) vs native MuJoCo (float64) over the first 20 control steps (0.5 s), healthy /
FR_knee free / FR_knee locked / locked+free with onsets inside the window. Each fixture has its
own bounds (`BOUNDS`, below): the scripted sinusoid and the untrained fixture policy move gently
and stay within a few float32 roundings of native; only the shipped trained gait gets the wider
bound its contact-rich dynamics call for.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import evaluate as ev
from mjx_quad.sim import faults, robot
from mjx_quad.sim.env import quat_to_rpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from eval_fixtures import FIXTURE_NOTE, REPO, load_eval_cli, make_fixture_policy, policy_dir  # noqa: E402

# Bounds per fixture: max |qpos| (rad, m), max |qvel| (rad/s, m/s) over the window, and how far a
# locked joint may move from its onset angle (rad).
#  * scripted: conftest's env under an open-loop 0.3 rad sinusoid (init noise 0.05). No feedback
#    amplifies rounding; the largest gap is the free-swinging FR knee (no PD holds it), where
#    float32 vs float64 rounding accumulates over 100 substeps to ~2e-5 rad / 3e-4 rad/s.
#  * fixture: the untrained policy (actions scaled by 0.3) closed loop: gentle, ~1e-6 / 3e-5; its
#    locks deflect by <= 1e-3 rad (standing loads on the soft brake).
#  * trained: the shipped gait. Its rollout is a closed loop through foot contacts that switch on
#    and off within one 5 ms substep, at the 25 N*m torque limit and joint speeds up to ~20 rad/s.
#    A rounding difference that moves a touchdown or a saturation by a fraction of a substep
#    changes that substep's impulse by O(1) of its size, and the policy reacts to the changed
#    state: the backends diverge exponentially in the number of contact events (chaotic contact
#    dynamics), not linearly in the rounding error. Velocities show it first: a 1e-3 share of one
#    substep's limit impulse on a shank (25 N*m * 5 ms * 1e-3 / ~0.013 kg m^2) is 1e-2 rad/s;
#    positions integrate such a kick over a few substeps (1e-2 rad/s * 5 ms ~ 5e-5 rad) -> 1e-4.
#    The brake is MuJoCo's soft equality (solref 0.01 s, damping ratio 1): a spring of stiffness
#    k = 1 / (d_max * timeconst * dampratio)^2 ~ 1e4 s^-2 per unit joint inertia, so a locked
#    joint deflects by its load acceleration / k; gait loads of hundreds of rad/s^2 give several
#    mrad, and the fault definition allows 1 degree.
BOUNDS = {
    "scripted": dict(qpos=5e-5, qvel=1e-3),
    "fixture": dict(qpos=1e-5, qvel=2e-4, lock=3e-3),
    "trained": dict(qpos=1e-4, qvel=1e-2, lock=np.deg2rad(1.0)),
}


def bounds(lp: "ev.LoadedPolicy") -> dict:
  """The trained bound for a trained policy, the fixture's for eval_fixtures' untrained actor."""
  return BOUNDS["fixture" if lp.meta.get("note") == FIXTURE_NOTE else "trained"]


COMPARE_STEPS = 20
DT = 0.025
# 4 robots = one compile shared with `eval.py --episodes 2` (2 faulty + 2 healthy)
COMPARE_SPECS = ["none", "FR_knee:free", "FR_knee:locked", "RL_hip:locked@0.2,FL_knee:free@0.1"]


eval_cli = load_eval_cli("eval_cli")


# ============================================================================ fixtures
@pytest.fixture(scope="session")
def eval_policy_dir(tmp_path_factory) -> str:
  """policies/fr_knee_free if shipped, else a fixture policy."""
  return policy_dir(str(tmp_path_factory.mktemp("eval_policy")))


@pytest.fixture(scope="session")
def eval_lp(eval_policy_dir) -> ev.LoadedPolicy:
  return ev.load(eval_policy_dir)


@pytest.fixture(scope="session")
def fixture_lp(tmp_path_factory) -> ev.LoadedPolicy:
  """Always the fixture policy: exported with EnvConfig() (the conftest env's gains and mapping)."""
  return ev.load(make_fixture_policy(str(tmp_path_factory.mktemp("eval_fixture_policy") / "p")))


@pytest.fixture(scope="session")
def compare_runs(eval_lp):
  """MJX rollout of the 4 COMPARE_SPECS robots, native closed loop, native open loop (MJX actions)."""
  keys = ev.start_keys(1, len(COMPARE_SPECS))
  f = ev.stack_faults([faults.parse(s) for s in COMPARE_SPECS])
  steps = ev.steps_for(eval_lp, None)  # the CLI's default length: shares its compile
  mjx_tr = ev.rollout_mjx(eval_lp, keys, f, steps, init_noise=0.0)
  closed = ev.rollout_native(eval_lp, keys, f, COMPARE_STEPS, init_noise=0.0)
  opened = ev.rollout_native(eval_lp, keys, f, COMPARE_STEPS, init_noise=0.0,
                             actions=mjx_tr["action"][:, :COMPARE_STEPS])
  return {"keys": keys, "fault": f, "mjx": mjx_tr, "closed": closed, "open": opened}


# ============================================================================ metrics, synthetic
def _synthetic(T=400, dt=DT):
  t = np.arange(T + 1) * dt
  Tf = T * dt
  healthy = np.stack([0.2 * t, np.zeros_like(t), np.full_like(t, 0.26)], -1)
  # sin(2*pi*t/2) peaks (= 1) at t = 0.5 s, a sample; y grows linearly to 4 mm at t = T
  faulty = np.stack([0.2 * t + 0.003 * np.sin(2 * np.pi * t / 2.0), 0.004 * t / Tf,
                     np.full_like(t, 0.26)], -1)
  return t, healthy, faulty


def test_trajectory_metrics_and_com_deviation_synthetic():
  t, h, f = _synthetic()
  dev = ev.com_deviation(f, h)
  assert dev["max_dx_mm"] == pytest.approx(3.0, abs=1e-9)
  assert dev["max_dy_mm"] == pytest.approx(4.0, abs=1e-9)
  mf = ev.trajectory_metrics(f, DT)
  assert mf["lateral_drift_mm"] == pytest.approx(4.0, abs=1e-9)
  assert mf["distance_m"] == pytest.approx(2.0, abs=1e-9)  # sin(10 pi) = 0 at t = 10 s
  assert mf["mean_speed_mps"] == pytest.approx(0.2, abs=1e-9)
  assert mf["fell"] is False and mf["time_to_fall_s"] is None
  assert mf["duration_s"] == pytest.approx(10.0)
  mh = ev.trajectory_metrics(h, DT)
  assert mh["lateral_drift_mm"] == 0.0 and mh["distance_m"] == pytest.approx(2.0)
  # drift is measured from y(0), not from y = 0
  assert ev.trajectory_metrics(f + [0.0, 0.05, 0.0], DT)["lateral_drift_mm"] == pytest.approx(4.0, abs=1e-9)
  assert ev.com_deviation(h, h) == {"max_dx_mm": 0.0, "max_dy_mm": 0.0}


def test_fall_masks_metrics_after_the_fall():
  t, h, f = _synthetic()
  k = 120  # falls at sample 120 = 3.0 s
  f = f.copy()
  f[k + 1:, 0] += 5.0  # garbage after the fall must not count
  f[k + 1:, 1] = np.nan
  fell = np.zeros(len(t), bool)
  fell[k:] = True  # the env keeps reporting 'fallen' afterwards
  valid = ev.valid_mask(fell)
  assert valid[: k + 1].all() and not valid[k + 1:].any()
  m = ev.trajectory_metrics(f, DT, fell)
  assert m["fell"] is True
  assert m["time_to_fall_s"] == pytest.approx(3.0)
  assert m["duration_s"] == pytest.approx(3.0)
  assert m["distance_m"] == pytest.approx(0.2 * 3.0 + 0.003 * np.sin(2 * np.pi * 3.0 / 2.0), abs=1e-12)
  assert m["mean_speed_mps"] == pytest.approx(m["distance_m"] / 3.0)
  assert m["lateral_drift_mm"] == pytest.approx(4.0 * 3.0 / 10.0, abs=1e-9)
  dev = ev.com_deviation(f, h, valid)
  assert dev["max_dx_mm"] == pytest.approx(3.0, abs=1e-9)
  assert dev["max_dy_mm"] == pytest.approx(1.2, abs=1e-9)
  # a fall flagged only at its sample (not afterwards) gives the same mask
  once = np.zeros(len(t), bool)
  once[k] = True
  np.testing.assert_array_equal(ev.valid_mask(once), valid)
  # non-finite physics without a fall flag: metrics stop at the last finite sample
  g = f.copy()
  g[k + 1:] = np.nan
  assert ev.trajectory_metrics(g, DT)["distance_m"] == pytest.approx(m["distance_m"])


def test_episode_metrics_and_summary_on_a_batch():
  t, h, f = _synthetic()
  fell = np.zeros((2, len(t)), bool)
  fell[0, 200:] = True
  traj = {"com": np.stack([f, h]), "fell": fell, "valid": ev.valid_mask(fell)}
  e_f = ev.episode_metrics(traj, 0, 1, DT)
  e_h = ev.episode_metrics(traj, 1, None, DT)
  assert set(ev.METRIC_KEYS) <= set(e_f)
  assert e_f["time_to_fall_s"] == pytest.approx(5.0)
  assert e_f["max_dy_mm"] == pytest.approx(2.0, abs=1e-9)  # y_f(5 s) = 2 mm, both up until then
  assert e_h["max_dx_mm"] == 0.0 and e_h["fell"] is False
  s = ev.summarize([e_f, e_h])
  assert s["success_rate"] == 0.5 and s["mean_time_to_fall_s"] == pytest.approx(5.0)
  assert s["max_dy_mm"] == pytest.approx(2.0, abs=1e-9)


def test_quat_to_rpy_np_matches_env():
  q = np.random.default_rng(0).normal(size=(16, 4))
  q /= np.linalg.norm(q, axis=-1, keepdims=True)
  want = np.stack([np.asarray(quat_to_rpy(jnp.asarray(x, jnp.float32))) for x in q])
  np.testing.assert_allclose(ev.quat_to_rpy_np(q), want, atol=1e-5)


def test_matrix_specs():
  specs = ev.matrix_specs()
  assert len(specs) == 25 and specs[0] == "none" and len(set(specs)) == 25
  for s in specs:
    faults.parse(s)
  assert all(s.endswith("@0.5") for s in ev.matrix_specs(0.5)[1:])
  assert all(s.endswith("@0..5") for s in ev.matrix_specs((0.0, 5.0))[1:])


def test_matrix_onsets_drawn_in_range_and_paired():
  on = ev.matrix_onsets((1.0, 3.0), seed=4, episodes=400)
  assert on.shape == (400,) and on.min() >= 1.0 and on.max() <= 3.0
  assert abs(on.mean() - 2.0) < 0.1 and on.std() > 0.5  # uniform on [1, 3]: mean 2, std 0.577
  assert np.array_equal(on, ev.matrix_onsets((1.0, 3.0), seed=4, episodes=400))
  assert not np.array_equal(on, ev.matrix_onsets((1.0, 3.0), seed=5, episodes=400))
  assert np.all(ev.matrix_onsets(0.7, seed=4, episodes=3) == np.float32(0.7))
  with pytest.raises(ev.EvalError, match="5"):
    ev.matrix_onsets((5.0, 1.0), seed=0, episodes=2)


# ============================================================================ actor
def test_jax_actor_matches_numpy_policy(eval_lp):
  pol = eval_lp.policy
  obs = np.random.default_rng(1).normal(0.0, 2.0, (64, pol.obs_size)).astype(np.float32)
  obs[:3] *= 100.0  # exercises the normaliser clip
  fn = jax.jit(ev.jax_actor(ev.activations(pol)))
  got = np.asarray(fn(ev.actor_params(pol), obs))
  np.testing.assert_allclose(got, pol(obs), atol=1e-5, rtol=0)


# ============================================================================ bad input
def _main(capsys, *argv):
  rc = eval_cli.main(list(argv))
  cap = capsys.readouterr()
  return rc, cap.out, cap.err


def test_bad_policy_dirs_give_one_line_errors(tmp_path, eval_policy_dir, capsys):
  missing = str(tmp_path / "nope")
  rc, _, err = _main(capsys, "--policy", missing, "--out", str(tmp_path / "o"))
  assert rc == 2 and err.startswith("error:") and missing in err and err.count("\n") == 1
  # corrupt policy.json
  bad = tmp_path / "bad_json"
  bad.mkdir()
  (bad / "policy.json").write_text("{not json")
  (bad / "actor.npz").write_bytes(open(os.path.join(eval_policy_dir, "actor.npz"), "rb").read())
  rc, _, err = _main(capsys, "--policy", str(bad), "--out", str(tmp_path / "o"))
  assert rc == 2 and err.startswith("error:") and "policy.json" in err and str(bad) in err
  # corrupt actor.npz
  bad2 = tmp_path / "bad_npz"
  bad2.mkdir()
  (bad2 / "policy.json").write_text(open(os.path.join(eval_policy_dir, "policy.json")).read())
  (bad2 / "actor.npz").write_bytes(b"not a zip")
  rc, _, err = _main(capsys, "--policy", str(bad2), "--out", str(tmp_path / "o"))
  assert rc == 2 and err.startswith("error:") and "actor.npz" in err
  # a valid policy.json of another format
  bad3 = tmp_path / "bad_format"
  bad3.mkdir()
  (bad3 / "policy.json").write_text(json.dumps({"format": "other/9"}))
  (bad3 / "actor.npz").write_bytes(open(os.path.join(eval_policy_dir, "actor.npz"), "rb").read())
  rc, _, err = _main(capsys, "--policy", str(bad3), "--out", str(tmp_path / "o"))
  assert rc == 2 and err.startswith("error:") and "other/9" in err


@pytest.mark.parametrize("args, bad", [
    (["--scenario", "seed-nope"], "seed-nope"),
    (["--fault", "FR_knee:wobbly"], "wobbly"),
    (["--fault", "XX_knee:free"], "XX_knee"),
    (["--fault", "FR_knee:free@-1"], "FR_knee:free@-1"),
    (["--backend", "bullet"], "bullet"),
    (["--episodes", "0"], "0"),
    (["--duration", "0"], "0"),
    (["--matrix", "--onset", "-1"], "-1"),
    (["--matrix", "--onset", "3..1"], "3..1"),
    (["--matrix", "--onset", "soon"], "soon"),
    (["--matrix", "--onset", "1000"], "1000"),
    (["--matrix", "--seed", "-3"], "--seed must be >= 0, got -3"),
    (["--double", "--onset", "0..10"], "--onset 0..10"),
    (["--scenario", "seed-sim", "--fault", "none"], "not both"),
])
def test_bad_arguments_give_one_line_errors(tmp_path, eval_policy_dir, capsys, args, bad):
  rc, _, err = _main(capsys, "--policy", eval_policy_dir, "--out", str(tmp_path / "o"), *args)
  assert rc == 2
  assert err.startswith("error:") and bad in err and err.count("\n") == 1, err


def test_cli_subprocess_error_has_no_traceback(tmp_path):
  env = dict(os.environ, PYTHONPATH=REPO)
  p = subprocess.run([sys.executable, os.path.join(REPO, "eval.py"), "--policy", str(tmp_path / "none"),
                      "--scenario", "seed-sim"], capture_output=True, text=True, env=env, cwd=REPO,
                     timeout=120)
  assert p.returncode == 2
  assert "Traceback" not in p.stderr
  assert p.stderr.strip().splitlines() == [f"error: policy directory not found: {str(tmp_path / 'none')!r}"]


# ============================================================================ the CLI end to end
SCENARIO_FILES = ["metrics.json", "trajectory.npz", "com_xy.png", "com_deviation.png", "attitude.png",
                  "joint_velocities.png", "joint_velocities_healthy.png"]


def _check_pngs(out, names):
  from PIL import Image
  for n in names:
    with Image.open(os.path.join(out, n)) as im:
      assert im.format == "PNG" and im.size[0] > 200, n


@pytest.mark.slow
def test_eval_cli_scenario_writes_every_file(eval_policy_dir, tmp_path, capsys):
  out = str(tmp_path / "seed-onset")
  rc, stdout, err = _main(capsys, "--policy", eval_policy_dir, "--scenario", "seed-onset",
                          "--episodes", "2", "--init-noise", "0", "--out", out)
  assert rc == 0, err
  for n in SCENARIO_FILES:
    assert os.path.isfile(os.path.join(out, n)), n
  _check_pngs(out, [n for n in SCENARIO_FILES if n.endswith(".png")])
  with open(os.path.join(out, "metrics.json")) as f:
    m = json.load(f)
  assert m["scenario"] == "seed-onset" and m["fault"] == "FR_knee:free@0.2"
  assert m["failed_joints"] == ["FR_knee"] and m["onset_s"] == pytest.approx(0.2)
  assert m["steps"] == 400 or m["steps"] == ev.steps_for(ev.load(eval_policy_dir), None)
  for run in ("faulty", "healthy"):
    assert set(ev.METRIC_KEYS) <= set(m[run])
  assert m["healthy"]["max_dx_mm"] == 0.0 and m["healthy"]["max_dy_mm"] == 0.0
  assert len(m["per_episode"]["faulty"]) == 2
  for n in SCENARIO_FILES:
    assert n in m["files"]
  # identical starts (init noise 0): both episodes agree, and before the onset faulty == healthy
  tr = np.load(os.path.join(out, "trajectory.npz"))
  np.testing.assert_allclose(tr["qpos"][0], tr["qpos"][1], atol=1e-6)
  k_on = int(round(0.2 / DT))
  np.testing.assert_allclose(tr["qpos"][0, :k_on + 1], tr["qpos"][2, :k_on + 1], atol=1e-6)
  assert np.abs(tr["qpos"][0, k_on + 2:] - tr["qpos"][2, k_on + 2:]).max() > 1e-4
  assert tr["com"].shape == (4, m["steps"] + 1, 3) and tr["action"].shape == (4, m["steps"], 12)
  assert "faulty" in stdout and "healthy" in stdout and "max|dx|" in stdout


@pytest.mark.slow
def test_eval_cli_matrix(eval_policy_dir, tmp_path, capsys):
  out = str(tmp_path / "matrix")
  rc, stdout, err = _main(capsys, "--policy", eval_policy_dir, "--matrix", "--episodes", "1",
                          "--duration", "2", "--onset", "0.5..1.5", "--out", out)
  assert rc == 0, err
  _check_pngs(out, ["matrix.png"])
  with open(os.path.join(out, "matrix.json")) as f:
    m = json.load(f)
  assert list(m["matrix"]) == list(robot.JOINT_NAMES)
  for j in robot.JOINT_NAMES:
    assert set(m["matrix"][j]) == {"free", "locked"}
    for cell in m["matrix"][j].values():
      assert 0.0 <= cell["success_rate"] <= 1.0 and cell["episodes"] == 1
      for k in ("mean_lateral_drift_mm", "mean_max_dy_mm", "speed_rel_healthy", "mean_speed_mps"):
        assert k in cell
  assert m["healthy"]["max_dy_mm"] == 0.0
  assert len(m["scenarios"]) == 25 and m["scenarios"][5] == "FR_knee:free@0.5..1.5"
  assert m["onset_s"] == [0.5, 1.5] and len(m["onsets_s"]) == 1 and 0.5 <= m["onsets_s"][0] <= 1.5
  for j in robot.JOINT_NAMES:
    assert j in stdout


def _has_video_or_reason(out, err):
  """A video where an off-screen GL context exists, else the one-line reason on stderr."""
  videos = [n for n in os.listdir(out) if n.startswith("rollout.")]
  if videos:
    assert videos[0] in ("rollout.mp4", "rollout.gif") and os.path.getsize(os.path.join(out, videos[0])) > 1000
    return True
  lines = [ln for ln in err.splitlines() if ln.startswith("video skipped:")]
  assert len(lines) == 1 and "no off-screen OpenGL context" in lines[0] and "MUJOCO_GL" in lines[0], err
  assert "Traceback" not in err
  return False


def test_eval_cli_native_backend(eval_policy_dir, tmp_path, capsys):
  """--backend mujoco: no compilation; a 1 s seed-sim run writes the same files (+ video or reason)."""
  out = str(tmp_path / "native")
  rc, stdout, err = _main(capsys, "--policy", eval_policy_dir, "--scenario", "seed-sim", "--backend", "mujoco",
                          "--duration", "1", "--out", out, "--video")
  assert rc == 0, err
  for n in SCENARIO_FILES:
    assert os.path.isfile(os.path.join(out, n)), n
  m = json.load(open(os.path.join(out, "metrics.json")))
  assert m["backend"] == "mujoco" and m["steps"] == 40 and m["onset_s"] == 0.0
  assert "mujoco" in stdout
  _has_video_or_reason(out, err)


def test_video_with_egl(eval_policy_dir, tmp_path):
  """MUJOCO_GL=egl in a fresh process (the GL platform is chosen at `import mujoco`): renders where
  EGL exists (Mesa or a GPU), else reports why in one line."""
  out = str(tmp_path / "video")
  env = dict(os.environ, PYTHONPATH=REPO, MUJOCO_GL="egl")
  p = subprocess.run([sys.executable, os.path.join(REPO, "eval.py"), "--policy", eval_policy_dir,
                      "--scenario", "seed-sim", "--backend", "mujoco", "--duration", "0.5", "--video",
                      "--out", out], capture_output=True, text=True, env=env, cwd=REPO, timeout=300)
  assert p.returncode == 0, p.stderr
  _has_video_or_reason(out, p.stderr)


def test_distribution_spec_is_sampled_per_episode(fixture_lp):
  res = ev.run_scenario(fixture_lp, "random", episodes=6, seed=3, backend="mujoco", duration_s=0.1)
  f = res["fault"]
  failed = np.asarray(f.free) | np.asarray(f.locked)
  assert not failed[6:].any()  # the healthy twins
  assert len({tuple(r) for r in failed[:6]}) > 1  # per-episode faults
  assert len(res["metrics"]["per_episode"]["faulty"]) == 6


# ============================================================================ MJX vs native MuJoCo
@pytest.mark.slow
@pytest.mark.parametrize("b", range(len(COMPARE_SPECS)), ids=COMPARE_SPECS)
def test_mjx_matches_native_policy_rollout(eval_lp, compare_runs, b):
  """The policy closed-loop (native obs from MjData as policy.json documents) and open loop
  (native fed MJX's actions): first 20 control steps within the policy's bounds."""
  tol = bounds(eval_lp)
  m = compare_runs["mjx"]
  for name in ("closed", "open"):
    n = compare_runs[name]
    dq = np.abs(m["qpos"][b, :COMPARE_STEPS + 1] - n["qpos"][b]).max()
    dv = np.abs(m["qvel"][b, :COMPARE_STEPS + 1] - n["qvel"][b]).max()
    assert dq < tol["qpos"], (name, dq)
    assert dv < tol["qvel"], (name, dv)
    np.testing.assert_allclose(m["com"][b, :COMPARE_STEPS + 1], n["com"][b], atol=tol["qpos"])
  np.testing.assert_allclose(m["action"][b, :COMPARE_STEPS], compare_runs["closed"]["action"][b], atol=1e-3)


@pytest.mark.slow
def test_mjx_rollout_actions_are_the_numpy_policy_on_documented_obs(eval_lp, compare_runs):
  """Every MJX action = numpy Policy(obs built natively from the MJX state), to 1e-5: the jnp actor,
  the obs builder, the fault flags and the path error (a policy that observes it, as the shipped
  fr_knee_free does) agree with policy.json."""
  nr = ev.NativeRobot(eval_lp)
  m = compare_runs["mjx"]
  fdict = ev.fault_dicts(compare_runs["fault"])

  class _D:  # what the obs builder reads of an MjData
    def __init__(self, qpos, qvel, time):
      self.qpos, self.qvel, self.time = qpos.astype(np.float64), qvel.astype(np.float64), time

  for b in range(len(COMPARE_SPECS)):
    prev = np.zeros(12, np.float32)
    for k in range(COMPARE_STEPS):
      o = nr.obs(_D(m["qpos"][b, k], m["qvel"][b, k], k * DT), prev, *nr.active(fdict[b], k * DT))
      np.testing.assert_allclose(m["action"][b, k], eval_lp.policy(o), atol=1e-5, err_msg=f"{b} {k}")
      prev = m["action"][b, k]


@pytest.mark.slow
def test_mjx_faults_behave_in_the_rollout(eval_lp, compare_runs):
  """Locked joints hold their onset angle in both backends; identical starts (init noise 0)."""
  knee = robot.joint_index("FR_knee")
  lock_tol = bounds(eval_lp)["lock"]  # the soft brake's deflection under the policy's loads (BOUNDS)
  for name in ("mjx", "closed"):
    tr = compare_runs[name]
    q = tr["joint_pos"][2, :COMPARE_STEPS + 1, knee]  # FR_knee:locked from t = 0
    assert np.abs(q - q[0]).max() < lock_tol, (name, np.abs(q - q[0]).max())
    hip = robot.joint_index("RL_hip")  # RL_hip:locked@0.2
    q = tr["joint_pos"][3, :COMPARE_STEPS + 1, hip]
    assert np.abs(q[8:] - q[8]).max() < lock_tol
    np.testing.assert_allclose(tr["qpos"][:, 0], tr["qpos"][0:1, 0].repeat(4, 0))  # same start


@pytest.mark.slow
def test_mjx_matches_native_scripted_sinusoid(fixture_lp, jit_reset, jit_step, nbatch):
  """Open-loop sinusoid through conftest's env (init noise 0.05: also checks the native start pose
  and the native observation builder against env.reset/env.step)."""
  assert nbatch == len(COMPARE_SPECS)
  keys = ev.start_keys(3, nbatch)
  f = ev.stack_faults([faults.parse(s) for s in COMPARE_SPECS])
  t = np.arange(COMPARE_STEPS) * DT
  phase = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
  A = np.tile((0.3 * np.sin(2 * np.pi * 2.0 * t[:, None] + phase))[None], (nbatch, 1, 1)).astype(np.float32)
  s = jit_reset(jnp.asarray(keys), jax.tree.map(jnp.asarray, f))
  qs, vs, obs = [np.asarray(s.pipeline_state.qpos)], [np.asarray(s.pipeline_state.qvel)], [np.asarray(s.obs)]
  for k in range(COMPARE_STEPS):
    s = jit_step(s, jnp.asarray(A[:, k]))
    qs.append(np.asarray(s.pipeline_state.qpos))
    vs.append(np.asarray(s.pipeline_state.qvel))
    obs.append(np.asarray(s.obs))
  qm, vm, om = np.stack(qs, 1), np.stack(vs, 1), np.stack(obs, 1)
  noise = 0.05
  n = ev.rollout_native(fixture_lp, keys, f, COMPARE_STEPS, init_noise=noise, actions=A)
  np.testing.assert_allclose(qm[:, 0], n["qpos"][:, 0], atol=1e-6)  # same start pose
  assert np.abs(qm - n["qpos"]).max() < BOUNDS["scripted"]["qpos"]
  assert np.abs(vm - n["qvel"]).max() < BOUNDS["scripted"]["qvel"]
  # native observation of the MJX state == env obs
  nr = ev.NativeRobot(fixture_lp)
  fd = ev.fault_dicts(f)

  class _D:
    def __init__(self, qpos, qvel):
      self.qpos, self.qvel = qpos.astype(np.float64), qvel.astype(np.float64)

  for b in range(nbatch):
    for k in range(COMPARE_STEPS + 1):
      prev = A[b, k - 1] if k else np.zeros(12, np.float32)
      o = nr.obs(_D(qm[b, k], vm[b, k]), prev, *nr.active(fd[b], k * DT))
      np.testing.assert_allclose(o, om[b, k], atol=1e-6, err_msg=f"robot {b} step {k}")
