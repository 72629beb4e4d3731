"""The robustness suite: variants as data, the native perturbations against hand computations,
the native onboard observation against the MJX env's, MJX vs native under one fixed draw, and
`eval.py --robustness` end to end on a tiny untrained onboard policy.

Hand computations use the fixture policy's PD law: tau = clip(kp * (home + a * range - q) - kd *
dq, +-25), kp 60, kd 1.5, range 45 deg, physics dt 5 ms, 5 substeps per 25 ms control step.
"""
from __future__ import annotations

import importlib
import json
import os
import sys

import mujoco
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from eval_fixtures import load_eval_cli, make_fixture_policy  # noqa: E402
from mjx_quad import evaluate as ev  # noqa: E402
from mjx_quad.config import DRConfig, EnvConfig  # noqa: E402
from mjx_quad.evaluate import perturb, robustness  # noqa: E402
from mjx_quad.evaluate.perturb import Perturbation  # noqa: E402
from mjx_quad.sim import faults, robot  # noqa: E402

native = importlib.import_module("mjx_quad.evaluate.rollout_native")
eval_cli = load_eval_cli("eval_cli_robustness")
ONBOARD = EnvConfig(obs="onboard", observe_body_vel=True, observe_heading=True, history=2, observe_fault=True)
DT, S, LIMIT = 0.005, 5, 25.0


@pytest.fixture(scope="module")
def onboard_dir(tmp_path_factory) -> str:
  return make_fixture_policy(str(tmp_path_factory.mktemp("onboard") / "p"), env_config=ONBOARD)


@pytest.fixture(scope="module")
def lp(onboard_dir):
  return ev.load(onboard_dir)


def _healthy(n):
  return ev.stack_faults([faults.parse("none")] * n)


def _run(lp, actions, p=None, fault=None, record=("torque",), init_noise=0.0):
  keys = ev.start_keys(0, actions.shape[0])
  return ev.rollout_native(lp, keys, fault or _healthy(actions.shape[0]), actions.shape[1], init_noise,
                           actions=actions.astype(np.float32), perturbation=p, record=record)


def _dr(**kw):
  return Perturbation(dr=DRConfig(**{k: (v, v) for k, v in kw.items()}))


# ============================================================================ variants as data
def test_named_variants_and_their_data_round_trip():
  vs = robustness.parse_variants(None)
  assert [v.name for v in vs] == list(robustness.VARIANTS) and len(vs) == 14
  assert robustness.parse_variants("all") == vs
  got = {v.name: v.perturbation for v in robustness.parse_variants("latency_50ms,motor_x0.6,push_1.5mps")}
  assert got["latency_50ms"].dr.latency_s == (0.05, 0.05)
  assert got["motor_x0.6"].dr.motor_strength == (0.6, 0.6)
  assert got["push_1.5mps"].dr.push_speed == (1.5, 1.5) and got["push_1.5mps"].push_window_s == (1.0, 5.0)
  assert robustness.VARIANTS["rough_floor"].perturbation.native_only
  assert not robustness.VARIANTS["sensor_noise"].perturbation.native_only
  for v in vs:  # each definition rebuilds from its JSON
    assert Perturbation.from_dict(json.loads(json.dumps(v.perturbation.to_dict()))) == v.perturbation
  (ad,) = robustness.parse_variants("latency_s=0.01..0.03+motor_strength=0.8+floor=rough")
  assert ad.perturbation == Perturbation(dr=DRConfig(latency_s=(0.01, 0.03), motor_strength=(0.8, 0.8)),
                                         floor="rough")
  assert robustness.definition(ad) == "motor_strength=(0.8, 0.8), latency_s=(0.01, 0.03), floor=rough"
  assert "latency_50ms" in robustness.variant_table(vs) and "latency_s=(0.05, 0.05)" in robustness.variant_table(vs)


@pytest.mark.parametrize("text, words", [
    ("latency_s=-0.01", ("latency_s", "negative")),
    ("latency_s=0.05..0.01", ("latency_s", "inverted")),
    ("noise_level=-1", ("noise_level", ">= 0")),
    ("noise_level=1..2", ("noise_level", "one value")),
    ("motor_strength=abc", ("motor_strength", "not a number")),
    ("floor=ice", ("floor", "ice")),
    ("push_window_s=1..5", ("push_window_s", "push_speed")),
    ("bogus", ("bogus", "unknown")),
    ("gravity=2", ("gravity", "unknown field")),
    ("nominal,nominal", ("nominal", "twice")),
])
def test_malformed_variants_are_refused_in_one_line(text, words):
  with pytest.raises(ev.EvalError) as e:
    robustness.parse_variants(text)
  assert "\n" not in str(e.value) and all(w in str(e.value) for w in words), str(e.value)


def test_cases_and_their_onsets():
  """49 cases x 3 starts, case-major: healthy, 24 faults from 0 s, 24 from each start's mid onset."""
  fault, mid = robustness.case_faults((1.0, 5.0), 7, 3)
  specs = robustness.case_specs((1.0, 5.0))
  assert len(specs) == 49 and specs[1] == "FR_abd:free" and specs[25] == "FR_abd:free@1..5"
  np.testing.assert_array_equal(mid, ev.matrix_onsets((1.0, 5.0), 7, 3))
  assert np.all((mid >= 1.0) & (mid <= 5.0)) and len(set(mid.tolist())) == 3
  on = np.asarray(fault.onset_s).reshape(49, 3, 12)
  failed = (np.asarray(fault.free) | np.asarray(fault.locked)).reshape(49, 3, 12)
  assert not failed[0].any() and np.all(np.isinf(on[0]))
  for c in range(1, 49):
    j = robot.joint_index(specs[c].split(":")[0])
    assert failed[c, :, j].all() and failed[c].sum() == 3
    np.testing.assert_array_equal(on[c, :, j], 0.0 if c < 25 else mid)
    kind = specs[c].split(":")[1].split("@")[0]
    assert np.asarray(getattr(fault, kind)).reshape(49, 3, 12)[c, :, j].all()


def test_a_specialists_own_cases():
  """--fault FR_knee:free,RL_hip:locked with --robustness: healthy + those two at 0 s and mid-gait."""
  fault, mid = robustness.case_faults((1.0, 5.0), 7, 2, ["FR_knee:free", "RL_hip:locked"])
  specs = robustness.case_specs((1.0, 5.0), ["FR_knee:free", "RL_hip:locked"])
  assert specs == ["none", "FR_knee:free", "RL_hip:locked", "FR_knee:free@1..5", "RL_hip:locked@1..5"]
  on = np.asarray(fault.onset_s).reshape(5, 2, 12)
  knee, hip = robot.joint_index("FR_knee"), robot.joint_index("RL_hip")
  np.testing.assert_array_equal(on[1, :, knee], 0.0)
  np.testing.assert_array_equal(on[3, :, knee], mid)
  np.testing.assert_array_equal(on[4, :, hip], mid)
  assert np.asarray(fault.free).reshape(5, 2, 12)[[1, 3], :, knee].all()
  assert np.asarray(fault.locked).reshape(5, 2, 12)[[2, 4], :, hip].all()
  assert not (np.asarray(fault.free) | np.asarray(fault.locked)).reshape(5, 2, 12)[0].any()
  for bad in (["FR_knee:free@1"], ["FR_kne:free"], []):
    with pytest.raises(ev.EvalError, match="robustness cases must be single faults"):
      robustness.case_specs(0.0, bad)


def test_variant_summary_by_hand():
  cells = {"none": robustness.cell([{"fell": False, "mean_speed_mps": 0.2}, {"fell": False, "mean_speed_mps": 0.18}]),
           "A:free": robustness.cell([{"fell": True, "mean_speed_mps": 0.1}, {"fell": False, "mean_speed_mps": 0.2}]),
           "B:free": robustness.cell([{"fell": True, "mean_speed_mps": 0.3}, {"fell": False, "mean_speed_mps": 0.2}])}
  assert cells["A:free"] == {"no_fall": 0.5, "mean_speed_mps": pytest.approx(0.15),
                             "speed_min_max": [0.1, 0.2], "fell": [True, False]}
  r = robustness.summarize_variant(cells, target_speed=0.2)
  assert r["overall_no_fall"] == pytest.approx(4 / 6)
  assert (r["worst_case"], r["worst_no_fall"]) == ("A:free", 0.5)  # ties: the slower
  assert r["healthy_speed_mps"] == pytest.approx(0.19) and r["healthy_speed_rel_target"] == pytest.approx(0.95)


def test_cli_refuses_a_negative_latency_in_one_line(onboard_dir, tmp_path, capsys):
  rc = eval_cli.main(["--policy", onboard_dir, "--robustness", "latency_s=-0.025", "--out", str(tmp_path)])
  err = capsys.readouterr().err.strip().splitlines()
  assert rc == 2 and len(err) == 1 and err[0].startswith("error: variant 'latency_s=-0.025'"), err
  assert "latency_s" in err[0] and "negative" in err[0]


# ============================================================================ native perturbations
@pytest.mark.parametrize("latency_s", [0.0, 0.012, 0.025, 0.05])
def test_latency_switches_the_torque_at_the_substep_it_names(lp, latency_s):
  """Action 0 until step k0, then +1 (every joint's PD error 45 deg: +25 N*m, clipped): the torque
  jumps at global substep k0 * 5 + round(latency / 5 ms); before it the robot runs exactly as
  under zeros."""
  k0, T = 2, 8
  A = np.zeros((1, T, 12))
  A[:, k0:] = 1.0
  lat = _run(lp, A, _dr(latency_s=latency_s))["torque"][0]
  zero = _run(lp, np.zeros((1, T, 12)))["torque"][0]
  g = k0 * S + int(round(latency_s / DT))  # by hand: 10, 12, 15, 20
  np.testing.assert_array_equal(lat[:g], zero[:g])
  np.testing.assert_array_equal(lat[g], np.full(12, LIMIT))
  assert not np.all(zero[g] == LIMIT)


def test_a_latency_longer_than_a_control_step_keeps_the_older_actions(lp):
  """35 ms = 7 substeps: +1 computed at step 2 acts from substep 17 on, -1 of step 3 from 22 on
  (the first substep of each: the PD error of 45 deg saturates the motor)."""
  A = np.zeros((1, 6, 12))
  A[:, 2], A[:, 3:] = 1.0, -1.0
  tau = _run(lp, A, _dr(latency_s=0.035))["torque"][0]
  zero = _run(lp, np.zeros((1, 6, 12)))["torque"][0]
  np.testing.assert_array_equal(tau[:17], zero[:17])
  np.testing.assert_array_equal(tau[17], LIMIT)
  assert not np.all(tau[21] == -LIMIT)
  np.testing.assert_array_equal(tau[22], -LIMIT)


def test_motor_strength_and_gain_error_scale_the_pd_torque(lp):
  """First substep (q = the start pose, dq = 0): tau = s * clip(kp_scale * kp * (home + a * range - q0))."""
  a = np.random.default_rng(0).uniform(-0.3, 0.3, 12)
  A = np.tile(a, (1, 1, 1))
  nr = ev.NativeRobot(lp)
  q0 = nr.initial_qpos(ev.start_keys(0, 1)[0], 0.0)[nr.qadr]
  pd = 60.0 * (nr.home + a.astype(np.float32) * np.deg2rad(45.0) - q0)
  nominal = _run(lp, A)["torque"][0]
  np.testing.assert_allclose(nominal[0], np.clip(pd, -LIMIT, LIMIT), rtol=1e-12)
  half = _run(lp, A, _dr(motor_strength=0.5))["torque"][0]
  np.testing.assert_allclose(half[0], 0.5 * nominal[0], rtol=1e-12)
  gains = _run(lp, A, _dr(kp_scale=1.2, motor_strength=0.7))["torque"][0]
  np.testing.assert_allclose(gains[0], 0.7 * np.clip(1.2 * pd, -LIMIT, LIMIT), rtol=1e-12)
  free = _run(lp, A, _dr(motor_strength=0.5), fault=ev.stack_faults([faults.parse("FR_knee:free")]))
  assert np.all(free["torque"][0][:, robot.joint_index("FR_knee")] == 0.0)


def test_model_fields_follow_the_draw(lp):
  nr = ev.NativeRobot(lp)
  base = nr.model
  p = Perturbation(dr=DRConfig(friction=(0.3, 0.3), mass_scale=(1.3, 1.3), torso_mass_add=(0.5, 0.5),
                               com_offset=0.02, damping_scale=(2.0, 2.0), armature_scale=(0.5, 0.5),
                               frictionloss_scale=(3.0, 3.0)), solver="accurate")
  key = ev.start_keys(0, 1)[0]
  draw = perturb.sample(p, key, 12, DT)
  assert np.all(np.abs(draw["com_offset"]) <= 0.02) and np.any(draw["com_offset"] != 0)
  m = perturb.robot_model(base, draw, p, nr.torso, nr.dadr)
  np.testing.assert_allclose(m.geom_friction[:, 0], 0.3 * base.geom_friction[:, 0])
  np.testing.assert_array_equal(m.geom_friction[:, 1:], base.geom_friction[:, 1:])
  want = 1.3 * base.body_mass
  want[nr.torso] += 0.5
  np.testing.assert_allclose(m.body_mass, want)
  np.testing.assert_allclose(m.body_inertia, 1.3 * base.body_inertia)
  np.testing.assert_allclose(m.body_ipos[nr.torso], base.body_ipos[nr.torso] + draw["com_offset"])
  free_dofs = np.setdiff1d(np.arange(base.nv), nr.dadr)
  for f, s in (("dof_damping", 2.0), ("dof_armature", 0.5), ("dof_frictionloss", 3.0)):
    np.testing.assert_allclose(getattr(m, f)[nr.dadr], s * getattr(base, f)[nr.dadr])
    np.testing.assert_array_equal(getattr(m, f)[free_dofs], getattr(base, f)[free_dofs])
  assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST and m.opt.iterations == 100
  assert base.opt.iterations == 4 and base.body_mass[nr.torso] != m.body_mass[nr.torso]  # a copy
  # the whole robot's COM from the new masses, by hand: sum(m_i * xipos_i) / sum(m_i)
  d = mujoco.MjData(m)
  mujoco.mj_resetDataKeyframe(m, d, nr.key_home)
  mujoco.mj_forward(m, d)
  np.testing.assert_allclose(d.subtree_com[nr.torso], (m.body_mass[1:, None] * d.xipos[1:]).sum(0)
                             / m.body_mass[1:].sum(), atol=1e-12)


def test_rough_floor_recipe():
  """Domes: one sphere per grid point, jittered, its top h above the floor, all drawn (dx, dy, h)
  per point in x-major order from default_rng(0); colliding as the floor does."""
  r = perturb.ROUGH_FLOOR
  base = robot.load_model(robot.DEFAULT_MODEL)
  m = perturb.rough_model(robot.DEFAULT_MODEL)
  xs = np.arange(-1.5, 5.5 + 1e-9, 0.2)
  ys = np.arange(-2.5, 2.5 + 1e-9, 0.2)
  assert (len(xs), len(ys)) == (36, 26) and m.ngeom == base.ngeom + 936
  rng = np.random.default_rng(0)
  floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
  for x in xs:
    for y in ys:
      dx, dy = rng.uniform(-0.05, 0.05, 2)
      h = rng.uniform(0.0, 0.02)
      g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"bump_{x:+.2f}_{y:+.2f}")
      assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE and m.geom_size[g, 0] == r["radius_m"] == 0.1
      np.testing.assert_allclose(m.geom_pos[g], [x + dx, y + dy, h - 0.1], atol=1e-12)
      assert (m.geom_contype[g], m.geom_conaffinity[g]) == (m.geom_contype[floor], m.geom_conaffinity[floor])
      np.testing.assert_array_equal(m.geom_friction[g], m.geom_friction[floor])
  for f in ("nbody", "njnt", "nu", "neq", "nkey"):
    assert getattr(m, f) == getattr(base, f), f


def test_hfield_floor_recipe():
  base = robot.load_model(robot.DEFAULT_MODEL)
  m = perturb.rough_model(robot.DEFAULT_MODEL, floor="hfield")
  floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
  assert floor == mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_GEOM, "floor")
  assert m.geom_type[floor] == mujoco.mjtGeom.mjGEOM_HFIELD and (m.nhfield, m.hfield_nrow[0]) == (1, 101)
  np.testing.assert_allclose(m.hfield_size[0], [5.0, 5.0, 0.02, 0.1])
  np.testing.assert_allclose(m.geom_pos[floor], [0.0, 0.0, -0.01])
  h = np.random.default_rng(0).uniform(0.0, 1.0, 101 * 101)
  np.testing.assert_allclose(m.hfield_data, (h - h.min()) / (h.max() - h.min()), atol=1e-6)
  for f in ("nbody", "njnt", "nu", "neq", "ngeom", "nkey"):
    assert getattr(m, f) == getattr(base, f), f


def test_rough_floor_on_a_robot_spec_is_skipped_in_one_line(tmp_path):
  """A spec's world (Go2) keeps no MjSpec to edit: the suite skips the rough floor, runs the rest."""
  go2 = ev.load(make_fixture_policy(str(tmp_path / "go2"), env_config=EnvConfig(robot="go2")))
  said = []
  m = robustness.run_suite(go2, robustness.parse_variants("rough_floor,motor_x0.5"), episodes=1,
                           duration_s=0.05, mid_onset_s=0.025, say=said.append)
  assert list(m["variants"]) == ["motor_x0.5"] and list(m["skipped"]) == ["rough_floor"]
  assert "mjspec" in m["skipped"]["rough_floor"] and "\n" not in m["skipped"]["rough_floor"]
  assert any(s.startswith("robustness: rough_floor skipped") for s in said)


def test_push_kicks_the_torso_once_by_its_speed(lp):
  """One 1 m/s kick due at 0.1 s: applied at control step 4, once; the torso's horizontal velocity
  one step later differs from the unpushed run's by about the kick (the feet's friction takes a
  little of it within 25 ms)."""
  p = Perturbation(dr=DRConfig(push_speed=(1.0, 1.0), push_interval_s=(1e3, 1e3)), push_window_s=(0.1, 0.1))
  A = np.zeros((2, 8, 12))
  pushed = _run(lp, A, p, record=("kick",))
  plain = _run(lp, A)
  norm = np.linalg.norm(pushed["kick"], axis=-1)
  np.testing.assert_allclose(norm[:, 4], 1.0)
  np.testing.assert_array_equal(np.delete(norm, 4, axis=1), 0.0)
  assert np.abs(pushed["kick"][0, 4] - pushed["kick"][1, 4]).max() > 1e-3  # directions per robot
  np.testing.assert_array_equal(pushed["qvel"][:, :5], plain["qvel"][:, :5])
  dv = pushed["qvel"][:, 5, :2] - plain["qvel"][:, 5, :2]
  assert np.linalg.norm(dv - pushed["kick"][:, 4], axis=-1).max() < 0.2
  key = ev.start_keys(0, 1)[0]
  w = Perturbation(dr=p.dr, push_window_s=(1.0, 5.0))
  assert 1.0 <= perturb.first_push_time(w, key) <= 5.0  # in the window; MJX reads the same time


def test_sensor_noise_is_on_the_measured_values_and_in_the_history(lp):
  A = np.zeros((1, 3, 12))
  noisy = _run(lp, A, Perturbation(dr=DRConfig(noise_level=1.0)), record=("obs",))["obs"][0]
  clean = _run(lp, A, record=("obs",))["obs"][0]
  terms = {t["name"]: (t["offset"], t["size"]) for t in lp.meta["observation"]["terms"]}
  # before scaling: joint_vel's noise is 1.5 rad/s * its 0.1 scale
  for name, bound in (("joint_pos", 0.03), ("joint_vel", 0.15), ("ang_vel", 0.2), ("gravity", 0.05),
                      ("lin_vel_body", 0.1)):
    o, s = terms[name]
    d = np.abs(noisy[0, o:o + s] - clean[0, o:o + s])
    assert d.max() <= bound * (1 + 1e-5) and d.max() > (0.5 * bound if s == 12 else 0.0), (name, d.max())
  for name in ("prev_action", "fault_free", "fault_locked"):
    o, s = terms[name]
    np.testing.assert_array_equal(noisy[:, o:o + s], clean[:, o:o + s])
  o, s = terms["history"]
  base = 47
  np.testing.assert_array_equal(noisy[1, o:o + base], noisy[0, :base])  # the noisy values, newest first
  np.testing.assert_array_equal(noisy[2, o + base:o + 2 * base], noisy[0, :base])


# ============================================================================ native obs == MJX obs
def test_native_onboard_observation_equals_the_mjx_envs(lp):
  import jax.numpy as jnp
  from mujoco import mjx
  from mjx_quad.sim.env import QuadrupedEnv
  env = QuadrupedEnv(ONBOARD)
  nr = ev.NativeRobot(lp)
  assert nr.base == 47 and nr.history == 2
  rng = np.random.default_rng(3)
  m = env.mj_model
  d = mujoco.MjData(m)
  mujoco.mj_resetDataKeyframe(m, d, nr.key_home)
  q = rng.normal(size=4)
  d.qpos[3:7] = q / np.linalg.norm(q)
  d.qpos[nr.qadr] += rng.uniform(-0.3, 0.3, 12)
  d.qvel[:] = rng.normal(0, 1.0, m.nv)
  d.time = 0.3
  prev = rng.uniform(-1, 1, 12).astype(np.float32)
  hist = rng.normal(size=(2, 47)).astype(np.float32)
  fault = faults.parse("FR_knee:free@0.2,RL_hip:locked@0.5")
  data = mjx.put_data(m, d)
  want = np.asarray(env._obs(data, env._measure(data), jnp.asarray(prev), fault, jnp.asarray(hist)))
  fd = ev.fault_dicts(ev.stack_faults([fault]))[0]
  got = nr.obs(d, prev, *nr.active(fd, d.time), hist)
  np.testing.assert_allclose(got, want, atol=2e-6)
  # one term by hand: a torso yawed by 90 deg moving along world x moves along body -y
  d.qpos[3:7] = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]
  d.qvel[0:3] = [1.0, 0.0, 0.0]
  o, s = [(t["offset"], t["size"]) for t in lp.meta["observation"]["terms"] if t["name"] == "lin_vel_body"][0]
  np.testing.assert_allclose(nr.obs(d, prev, *nr.active(fd, d.time), hist)[o:o + s], [0.0, -1.0, 0.0], atol=1e-6)
  # ... and heads 90 deg left of the start: (cos, sin) = (0, 1)
  o, s = [(t["offset"], t["size"]) for t in lp.meta["observation"]["terms"] if t["name"] == "heading"][0]
  np.testing.assert_allclose(nr.obs(d, prev, *nr.active(fd, d.time), hist)[o:o + s], [0.0, 1.0], atol=1e-6)


@pytest.mark.slow
def test_mjx_matches_native_under_a_fixed_draw(lp):
  """The same fixed DRConfig (friction, masses, joint damping, motor, gains, a 2-substep latency)
  in MJX (randomize.py) and natively (perturb.py): closed-loop rollouts agree, COM included."""
  p = Perturbation(dr=DRConfig(friction=(0.6, 0.6), mass_scale=(1.3, 1.3), torso_mass_add=(0.4, 0.4),
                               damping_scale=(1.5, 1.5), armature_scale=(1.2, 1.2),
                               motor_strength=(0.7, 0.7), kp_scale=(1.1, 1.1), kd_scale=(0.9, 0.9),
                               latency_s=(0.012, 0.012)))
  keys = ev.start_keys(5, 2)
  fault = ev.stack_faults([faults.parse("none"), faults.parse("FR_knee:free@0.05")])
  m = ev.rollout_mjx(lp, keys, fault, 10, perturbation=p)
  n = ev.rollout_native(lp, keys, fault, 10, perturbation=p)
  plain = ev.rollout_native(lp, keys, fault, 10)
  assert np.abs(n["qpos"] - plain["qpos"]).max() > 1e-3  # the draw matters
  assert np.abs(m["qpos"] - n["qpos"]).max() < 1e-5  # measured 4e-7 (float32 MJX vs float64)
  assert np.abs(m["com"] - n["com"]).max() < 1e-5
  with pytest.raises(ValueError, match="rough floor"):
    ev.rollout_mjx(lp, keys, fault, 10, perturbation=Perturbation(floor="rough"))
  # a push window: MJX kicks at the native time (step 4, 0.1 s), in its own direction
  push = Perturbation(dr=DRConfig(push_speed=(1.0, 1.0), push_interval_s=(1e3, 1e3)), push_window_s=(0.1, 0.1))
  m = ev.rollout_mjx(lp, keys, fault, 6, perturbation=push)
  n = ev.rollout_native(lp, keys, fault, 6, perturbation=push)
  assert np.abs(m["qpos"][:, :5] - n["qpos"][:, :5]).max() < 1e-5
  for t in (m, n):  # before the kick the robot barely moves; after it the torso goes at about 1 m/s
    speed = np.linalg.norm(t["qvel"][:, 4:6, :2], axis=-1)
    assert np.all(speed[:, 0] < 0.3) and np.all(speed[:, 1] > 0.7), speed


# ============================================================================ eval.py end to end
def test_eval_cli_robustness_writes_table_json_and_heatmap(onboard_dir, tmp_path, capsys):
  out = str(tmp_path / "rob")
  rc = eval_cli.main(["--policy", onboard_dir, "--robustness", "--episodes", "1", "--duration", "0.25",
                      "--onset", "0.1..0.2", "--out", out])
  cap = capsys.readouterr()
  assert rc == 0, cap.err
  m = json.load(open(os.path.join(out, "robustness.json")))
  assert m["backend"] == "mujoco" and m["episodes"] == 1 and m["init_noise"] == ONBOARD.init_noise
  assert list(m["variants"]) == list(robustness.VARIANTS) and not m["skipped"]
  assert len(m["cases"]) == 49 and m["cases"][0] == "none" and m["cases"][-1] == "RL_knee:locked@0.1..0.2"
  assert 0.1 <= m["mid_onsets_s"][0] <= 0.2
  for name, r in m["variants"].items():
    assert set(r["cases"]) == set(m["cases"]) and 0.0 <= r["overall_no_fall"] <= 1.0
    assert r["worst_case"] in m["cases"] and r["perturbation"] == robustness.VARIANTS[name].perturbation.to_dict()
  text = open(os.path.join(out, "robustness.txt")).read()
  for name in robustness.VARIANTS:
    assert name in text and name in cap.out
  assert "RL_knee:locked@0.1..0.2" in text and "no kick" in cap.out  # the 1-5 s kick is past 0.25 s
  from PIL import Image
  with Image.open(os.path.join(out, "robustness.png")) as im:
    assert im.format == "PNG" and im.size[0] > 400


def test_eval_cli_robustness_on_mjx_skips_the_native_only_variants(onboard_dir, tmp_path, capsys):
  out = str(tmp_path / "rob_mjx")
  rc = eval_cli.main(["--policy", onboard_dir, "--robustness", "rough_floor,accurate_solver", "--backend",
                      "mjx", "--episodes", "1", "--duration", "0.25", "--onset", "0.1", "--out", out])
  cap = capsys.readouterr()
  assert rc == 0, cap.err
  m = json.load(open(os.path.join(out, "robustness.json")))
  assert m["variants"] == {} and set(m["skipped"]) == {"rough_floor", "accurate_solver"}
  assert len([ln for ln in cap.out.splitlines() if "skipped on mjx" in ln]) == 2


def test_eval_cli_episodes_are_different_starts(onboard_dir, tmp_path, capsys):
  """The issue's complaint: --episodes N rolled out one trajectory N times (init noise 0)."""
  out = str(tmp_path / "scen")
  rc = eval_cli.main(["--policy", onboard_dir, "--scenario", "seed-sim", "--episodes", "2", "--backend",
                      "mujoco", "--duration", "0.1", "--out", out])
  cap = capsys.readouterr()
  assert rc == 0, cap.err
  m = json.load(open(os.path.join(out, "metrics.json")))
  assert m["init_noise"] == ONBOARD.init_noise == 0.05
  tr = np.load(os.path.join(out, "trajectory.npz"))
  assert np.abs(tr["qpos"][0, 0] - tr["qpos"][1, 0]).max() > 1e-3
  np.testing.assert_array_equal(tr["qpos"][0, 0], tr["qpos"][2, 0])  # faulty and healthy share the start
  assert "spread over the 2 starts" in cap.out
