"""Bring your own robot: robot specs, the world built with MjSpec, the vendored Unitree Go2.

Bad specs fail with one line naming the bad name; the built world has one torque motor and one
lock per joint, feet-only contacts and a floor; our robot through its spec steps bit for bit like
the default environment; MJX and native MuJoCo agree on the Go2.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_quad import evaluate as ev
from mjx_quad.deploy import export
from mjx_quad.sim import faults, robot, robot_spec, world
from mjx_quad.config import EnvConfig
from mjx_quad.sim.env import QuadrupedEnv

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GO2_DIR = os.path.join(robot.MODEL_DIR, "go2")
GO2_SPEC = os.path.join(GO2_DIR, "go2.json")
GO2_XML = os.path.join(GO2_DIR, "go2.xml")
OUR_SPEC = os.path.join(robot.MODEL_DIR, "quadruped.json")
NB = 4  # robots per batched call (conftest's NBATCH: the default env's compile is shared)


def _spec_file(tmp_path, **changes) -> str:
  """A copy of the Go2 spec in tmp_path (MJCF path rewritten relative to it) with `changes`."""
  with open(GO2_SPEC) as f:
    d = json.load(f)
  d["mjcf"] = os.path.relpath(GO2_XML, tmp_path)
  d.update(changes)
  p = os.path.join(tmp_path, "robot.json")
  with open(p, "w") as f:
    json.dump(d, f)
  return p


def _one_line_error(path, match):
  with pytest.raises(ValueError, match=match) as e:
    robot_spec.load(path)
  assert "\n" not in str(e.value), str(e.value)
  return str(e.value)


# ----------------------------------------------------------------------------- spec validation
def test_vendored_specs_load():
  s = robot_spec.load("go2")
  assert s.path == GO2_SPEC and s.mjcf == GO2_XML and s.torso == "base" and s.keyframe == "home"
  assert robot_spec.load("models/go2/go2.json") == s
  assert robot_spec.load("/another/checkout/models/go2/go2.json") == s  # a path from another machine
  ours = robot_spec.load(OUR_SPEC)
  assert ours.joints == robot.JOINT_NAMES and ours.feet == robot.FOOT_GEOMS
  assert ours.torso == robot.TORSO_BODY and ours.keyframe == robot.HOME_KEY


def test_missing_joint(tmp_path):
  with open(GO2_SPEC) as f:
    joints = json.load(f)["joints"]
  joints[5] = "FL_knee_joint"
  msg = _one_line_error(_spec_file(tmp_path, joints=joints), "'FL_knee_joint'")
  assert "FL_knee" in msg and "not found" in msg


def test_non_hinge_joint(tmp_path):
  with open(OUR_SPEC) as f:
    d = json.load(f)
  d["mjcf"] = os.path.relpath(robot.DEFAULT_MODEL, tmp_path)
  d["joints"][0] = "root"  # the torso's free joint
  p = os.path.join(tmp_path, "ours.json")
  with open(p, "w") as f:
    json.dump(d, f)
  msg = _one_line_error(p, "'root'")
  assert "not a hinge" in msg


def test_wrong_foot_geom(tmp_path):
  _one_line_error(_spec_file(tmp_path, feet=["FR", "FL", "RR", "RL_foot"]), "'RL_foot'")
  # a foot that exists but hangs on another leg
  msg = _one_line_error(_spec_file(tmp_path, feet=["FL", "FR", "RR", "RL"]), "'FL'")
  assert "not below the FR knee" in msg


def test_missing_keyframe_and_torso(tmp_path):
  _one_line_error(_spec_file(tmp_path, keyframe="stand"), "keyframe 'stand'")
  _one_line_error(_spec_file(tmp_path, torso="trunk"), "torso body 'trunk'")


def test_bad_fields(tmp_path):
  _one_line_error(_spec_file(tmp_path, nominal_height=-1), "nominal_height")
  _one_line_error(_spec_file(tmp_path, kp="sixty"), "'kp'")
  _one_line_error(_spec_file(tmp_path, joints=["FR_hip_joint"]), "12 names")
  _one_line_error(_spec_file(tmp_path, colour="red"), "unknown fields")
  with pytest.raises(ValueError, match="not found"):
    robot_spec.load(os.path.join(tmp_path, "nope.json"))


# ----------------------------------------------------------------------------- the built world
@pytest.fixture(scope="module")
def go2_world():
  before = robot_spec.file_sha256(GO2_XML)
  w = world.build(robot_spec.load("go2"))
  assert robot_spec.file_sha256(GO2_XML) == before  # the user's file is only read
  return w


def test_world_has_one_motor_and_one_lock_per_joint(go2_world):
  m = go2_world.model
  assert m.nu == robot.NUM_JOINTS
  jid = [m.joint(n).id for n in go2_world.spec.joints]
  for ours, j in zip(robot.JOINT_NAMES, jid):
    a = m.actuator(ours)
    assert m.actuator_trntype[a.id] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a.id, 0] == j
    assert m.actuator_gaintype[a.id] == mujoco.mjtGain.mjGAIN_FIXED and m.actuator_gainprm[a.id, 0] == 1
    assert m.actuator_biastype[a.id] == mujoco.mjtBias.mjBIAS_NONE
    np.testing.assert_array_equal(m.actuator_gear[a.id], [1, 0, 0, 0, 0, 0])
    e = m.equality(f"{ours}_lock")
    assert m.eq_type[e.id] == mujoco.mjtEq.mjEQ_JOINT and m.eq_obj1id[e.id] == j
    assert m.eq_obj2id[e.id] == -1 and not m.eq_active0[e.id]
  assert m.neq == robot.NUM_JOINTS
  np.testing.assert_array_equal(m.key_ctrl, 0.0)


def test_world_feet_only_contacts_floor_and_options(go2_world):
  m = go2_world.model
  assert go2_world.floor_added
  floor = m.geom("floor").id
  assert m.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE and m.geom_bodyid[floor] == 0
  colliding = {m.geom(i).name for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]}
  assert colliding == {"floor", *go2_world.spec.feet}
  for f in go2_world.spec.feet:
    g = m.geom(f).id
    assert (m.geom_contype[g], m.geom_conaffinity[g]) == (0, 1)
  assert (m.geom_contype[floor], m.geom_conaffinity[floor]) == (1, 0)
  assert m.npair == 0
  # the vendored meshes are not on disk: dropped with their geoms
  assert m.nmesh == 0 and not (m.geom_type == mujoco.mjtGeom.mjGEOM_MESH).any()
  assert "base_0" in go2_world.dropped_meshes
  assert m.opt.timestep == 0.005 and m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
  assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER and m.opt.iterations == 4
  assert set(go2_world.files) == {"go2.json", "go2.xml"}
  info = robot.resolve(m, GO2_XML, spec=go2_world.spec)
  assert info.total_mass == pytest.approx(15.206408, abs=1e-6)  # Menagerie's inertials, meshes gone


def test_keep_collisions_keeps_the_models_filters(tmp_path):
  w = world.build(robot_spec.load(_spec_file(tmp_path, keep_collisions=True)))
  m = w.model
  assert sum(1 for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]) > 5


def test_our_world_through_its_spec_is_our_model():
  m0 = robot.load_model()
  m1 = world.build(robot_spec.load(OUR_SPEC)).model
  differ = []
  for name in dir(m0):
    a = getattr(m0, name, None)
    if isinstance(a, np.ndarray) and not name.startswith("_"):
      b = getattr(m1, name)
      if a.shape != b.shape or not np.array_equal(a, b):
        differ.append(name)
  # only the ctrl clamp: the built world's motors are unclamped (the env clips the torque)
  assert set(differ) <= {"actuator_ctrllimited", "actuator_ctrlrange"}, differ


def test_spec_gains_fill_defaults_but_explicit_values_win(tmp_path):
  cfg = EnvConfig(robot="go2")
  w = world.build(robot_spec.load("go2"))
  assert world.effective_config(cfg, w).nominal_height == 0.25
  assert world.effective_config(EnvConfig(robot="go2", nominal_height=0.3), w).nominal_height == 0.3
  w2 = world.build(robot_spec.load(_spec_file(tmp_path, kp=40.0, kd=1.0, torque_limit=30.0)))
  eff = world.effective_config(cfg, w2)
  assert (eff.kp, eff.kd, eff.torque_limit) == (40.0, 1.0, 30.0)
  assert world.effective_config(EnvConfig(), None) == EnvConfig()
  with pytest.raises(ValueError, match="exclusive"):
    EnvConfig(robot="go2", model_path=robot.DEFAULT_MODEL)


def test_position_servos_give_the_default_gains(tmp_path):
  xml = open(GO2_XML).read()
  for kind, cls in (("hip", "abduction"), ("thigh", "hip"), ("calf", "knee")):
    for leg in robot.LEGS:
      xml = xml.replace(f'<motor class="{cls}" name="{leg}_{kind}" joint="{leg}_{kind}_joint"/>',
                        f'<position class="{cls}" name="{leg}_{kind}" joint="{leg}_{kind}_joint" kp="35" '
                        f'kv="0.5" forcerange="-30 30"/>')
  os.makedirs(tmp_path / "servo")
  with open(tmp_path / "servo" / "go2.xml", "w") as f:
    f.write(xml)
  shutil.copy(GO2_SPEC, tmp_path / "servo" / "go2.json")
  w = world.build(robot_spec.load(str(tmp_path / "servo" / "go2.json")))
  assert w.model_gains == {"kp": 35.0, "kd": 0.5, "torque_limit": 30.0}
  assert w.model.nu == 12 and (w.model.actuator_biastype == mujoco.mjtBias.mjBIAS_NONE).all()


# ----------------------------------------------------------------------------- environments
def test_our_robot_through_its_spec_equals_the_default_env(jit_reset, jit_step, random_actions):
  env_spec = QuadrupedEnv(EnvConfig(fault="none", robot=OUR_SPEC))
  assert env_spec.config == EnvConfig(fault="none", robot=OUR_SPEC)  # our defaults stay
  reset = jax.jit(jax.vmap(env_spec.reset))
  step = jax.jit(jax.vmap(env_spec.step))
  keys = jax.random.split(jax.random.PRNGKey(3), NB)
  fault = jax.tree.map(lambda *x: jnp.stack(x), *[faults.parse(s) for s in (
      "none", "FR_knee:free@0.05", "RL_hip:locked@0.05", "FL_abd:locked=0.3@0,RR_knee:free")])
  a, b = jit_reset(keys, fault), reset(keys, fault)
  np.testing.assert_array_equal(np.asarray(a.obs), np.asarray(b.obs))
  for act in random_actions(7, 6, NB):
    a, b = jit_step(a, jnp.asarray(act)), step(b, jnp.asarray(act))
    np.testing.assert_array_equal(np.asarray(a.obs), np.asarray(b.obs))
    np.testing.assert_array_equal(np.asarray(a.reward), np.asarray(b.reward))
  assert np.asarray(a.pipeline_state.eq_active).any()  # the locks took part


@pytest.fixture(scope="module")
def go2_env():
  return QuadrupedEnv(EnvConfig(fault="none", robot="go2"))


def test_go2_mjx_step_matches_native_mujoco(go2_env):
  env = go2_env
  assert env.config.nominal_height == 0.25 and env.substeps == 5
  reset = jax.jit(jax.vmap(env.reset))
  step = jax.jit(jax.vmap(env.step))
  s = reset(jax.random.split(jax.random.PRNGKey(1), NB))
  q0 = np.asarray(s.pipeline_state.qpos, np.float64)
  acts = np.random.default_rng(0).uniform(-0.3, 0.3, (8, NB, 12)).astype(np.float32)
  for a in acts:
    s = step(s, jnp.asarray(a))
  q_mjx = np.asarray(s.pipeline_state.qpos)

  m, info, _ = world.load(env.config)
  cfg, rng = env.config, np.deg2rad(env.config.action_range_deg)
  for b in range(NB):
    d = mujoco.MjData(m)
    d.qpos[:] = q0[b]
    for a in acts[:, b].astype(np.float64):
      for _ in range(env.substeps):
        q, dq = d.qpos[info.qpos_adr], d.qvel[info.dof_adr]
        tau = cfg.kp * (info.home_joints + a * rng - q) - cfg.kd * dq
        d.ctrl[info.actuator_id] = np.clip(tau, -cfg.torque_limit, cfg.torque_limit)
        mujoco.mj_step(m, d)
    assert d.ncon > 0  # the feet are down: contacts are part of the comparison
    np.testing.assert_allclose(q_mjx[b], d.qpos, atol=5e-4)  # measured 7e-5 (float32 vs 64)


def test_policy_records_its_robot_and_eval_refuses_another(go2_env, tmp_path):
  obs = go2_env.observation_size
  params = {"params": {"Dense_0": {"kernel": np.zeros((obs, 12), np.float32),
                                   "bias": np.zeros(12, np.float32)}}}
  pdir = str(tmp_path / "go2_policy")
  export.save_policy(pdir, params, env=go2_env)
  meta = json.load(open(os.path.join(pdir, "policy.json")))
  rec = meta["robot"]
  assert rec["spec"] == "go2" and rec["name"] == "go2" and rec["torso"] == "base"
  assert rec["files"]["go2.xml"] == robot_spec.file_sha256(GO2_XML)
  assert rec["files"]["go2.json"] == robot_spec.file_sha256(GO2_SPEC)
  assert rec["model_joints"][2] == "FR_calf_joint"
  assert meta["env_config"]["nominal_height"] == 0.25

  lp = ev.load(pdir)
  assert ev.check_robot(lp) is lp
  with pytest.raises(export.PolicyError, match="trained on robot 'go2'") as e:
    ev.check_robot(lp, OUR_SPEC)
  assert "\n" not in str(e.value)
  # an identical copy elsewhere is the same robot; an edited one is not
  shutil.copytree(GO2_DIR, tmp_path / "copy")
  lp2 = ev.check_robot(lp, str(tmp_path / "copy" / "go2.json"))
  assert lp2.env_config.robot == str(tmp_path / "copy" / "go2.json")
  xml = (tmp_path / "copy" / "go2.xml").read_text().replace('damping="2"', 'damping="1"')
  (tmp_path / "copy" / "go2.xml").write_text(xml)
  with pytest.raises(export.PolicyError, match="MJCF"):
    ev.check_robot(lp, str(tmp_path / "copy" / "go2.json"))
  # the native backend builds the same world
  nr = ev.NativeRobot(lp)
  assert nr.model.nu == 12 and nr.model.geom("floor") is not None
  np.testing.assert_array_equal(nr.qadr, go2_env.robot.qpos_adr)

  r = subprocess.run([sys.executable, os.path.join(REPO, "eval.py"), "--policy", pdir, "--robot",
                      OUR_SPEC, "--quiet"], capture_output=True, text=True, cwd=REPO)
  assert r.returncode == 2
  lines = [l for l in r.stderr.splitlines() if l.startswith("error:")]
  assert len(lines) == 1 and "trained on robot 'go2'" in lines[0], r.stderr
