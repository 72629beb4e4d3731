"""The MJCF model: names, ranges, masses, keyframe; native MuJoCo as a second opinion;
the PD hold of the home pose stands in MJX."""
from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_quad.sim import robot
from mjx_quad.config import EnvConfig

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
XML = os.path.join(REPO, "models", "quadruped.xml")  # top-level symlink to the package's

EXPECTED_JOINTS = [
    "FR_abd", "FR_hip", "FR_knee", "FL_abd", "FL_hip", "FL_knee",
    "RR_abd", "RR_hip", "RR_knee", "RL_abd", "RL_hip", "RL_knee",
]
# ranges written in the MJCF, per joint kind (rad)
EXPECTED_RANGE = {"abd": (-0.87, 0.87), "hip": (-0.2, 1.95), "knee": (-2.75, -0.75)}
# hand sum of the <inertial> masses: torso 6.0 + 4 legs * (0.7 + 1.0 + 0.2)
EXPECTED_MASS = 6.0 + 4 * (0.7 + 1.0 + 0.2)
HOME_JOINTS = np.array([0.0, 0.9, -1.8] * 4)


@pytest.fixture(scope="module")
def mj_model():
  return mujoco.MjModel.from_xml_path(XML)


def _roll_pitch(quat):
  """(roll, pitch) of a (w, x, y, z) quaternion from the rotation matrix (mujoco)."""
  mat = np.zeros(9)
  mujoco.mju_quat2Mat(mat, np.asarray(quat, np.float64))
  R = mat.reshape(3, 3)
  return np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(np.clip(R[2, 0], -1, 1))


def test_symlink_points_to_package_model():
  assert os.path.samefile(XML, robot.DEFAULT_MODEL)


def test_joint_names_and_order(mj_model):
  assert list(robot.JOINT_NAMES) == EXPECTED_JOINTS
  hinges = [mj_model.joint(j).name for j in range(mj_model.njnt)
            if mj_model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
  assert hinges == EXPECTED_JOINTS
  assert mj_model.nu == 12 and mj_model.nq == 7 + 12 and mj_model.nv == 6 + 12


def test_joint_ranges(mj_model):
  for name in EXPECTED_JOINTS:
    j = mj_model.joint(name)
    assert mj_model.jnt_limited[j.id], name
    lo, hi = EXPECTED_RANGE[name.split("_")[1]]
    np.testing.assert_allclose(mj_model.jnt_range[j.id], [lo, hi], err_msg=name)
  info = robot.resolve(mj_model, XML)
  np.testing.assert_allclose(info.joint_range, [EXPECTED_RANGE[n.split("_")[1]] for n in EXPECTED_JOINTS])


def test_torso_free_joint_and_mass(mj_model):
  torso = mj_model.body("torso")
  assert mj_model.body_jntnum[torso.id] == 1
  jnt = mj_model.body_jntadr[torso.id]
  assert mj_model.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_FREE
  assert mj_model.jnt_qposadr[jnt] == 0 and mj_model.jnt_dofadr[jnt] == 0
  total = float(mj_model.body_subtreemass[torso.id])
  assert 10.0 <= total <= 15.0
  assert total == pytest.approx(EXPECTED_MASS, abs=1e-9)
  assert float(np.sum(mj_model.body_mass)) == pytest.approx(EXPECTED_MASS, abs=1e-9)
  assert robot.resolve(mj_model, XML).total_mass == pytest.approx(EXPECTED_MASS, abs=1e-9)


def test_four_foot_spheres_are_the_only_robot_colliders(mj_model):
  for leg in ("FR", "FL", "RR", "RL"):
    g = mj_model.geom(f"{leg}_foot")
    assert mj_model.geom_type[g.id] == mujoco.mjtGeom.mjGEOM_SPHERE
    assert mj_model.geom_size[g.id][0] == pytest.approx(0.022)
    assert mj_model.body(mj_model.geom_bodyid[g.id]).name == f"{leg}_calf"
  colliding = {mj_model.geom(i).name for i in range(mj_model.ngeom)
               if mj_model.geom_contype[i] or mj_model.geom_conaffinity[i]}
  assert colliding == {"floor", "FR_foot", "FL_foot", "RR_foot", "RL_foot"}


def test_home_keyframe(mj_model):
  key = mj_model.key("home")
  qpos = mj_model.key_qpos[key.id]
  np.testing.assert_allclose(qpos[:7], [0, 0, 0.283, 1, 0, 0, 0])
  adr = [mj_model.jnt_qposadr[mj_model.joint(n).id] for n in EXPECTED_JOINTS]
  np.testing.assert_allclose(qpos[adr], HOME_JOINTS)
  for n, q in zip(EXPECTED_JOINTS, HOME_JOINTS):
    lo, hi = mj_model.jnt_range[mj_model.joint(n).id]
    assert lo < q < hi, n
  info = robot.resolve(mj_model, XML)
  np.testing.assert_allclose(info.home_joints, HOME_JOINTS)


def test_actuators_and_locks(mj_model):
  """One torque motor per joint, +-25 N*m, gear 1; one (inactive) joint lock each."""
  for n in EXPECTED_JOINTS:
    a = mj_model.actuator(n)
    assert mj_model.actuator_trnid[a.id, 0] == mj_model.joint(n).id
    np.testing.assert_allclose(mj_model.actuator_ctrlrange[a.id], [-25, 25])
    assert mj_model.actuator_gear[a.id, 0] == 1.0
    e = mj_model.equality(f"{n}_lock")
    assert mj_model.eq_type[e.id] == mujoco.mjtEq.mjEQ_JOINT
    assert mj_model.eq_obj1id[e.id] == mj_model.joint(n).id
    assert not mj_model.eq_active0[e.id]


def test_joint_damping_positive(mj_model):
  for n in EXPECTED_JOINTS:
    assert mj_model.dof_damping[mj_model.jnt_dofadr[mj_model.joint(n).id]] > 0, n


def test_native_mujoco_loads_and_steps(mj_model):
  d = mujoco.MjData(mj_model)
  mujoco.mj_resetDataKeyframe(mj_model, d, mj_model.key("home").id)
  for _ in range(200):
    mujoco.mj_step(mj_model, d)
  assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
  assert d.time == pytest.approx(200 * 0.005)


def _native_pd_hold(m, seconds, cfg=EnvConfig()):
  """Native MuJoCo, PD hold of the home pose written out here (not the package's)."""
  d = mujoco.MjData(m)
  mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
  qadr = [m.jnt_qposadr[m.joint(n).id] for n in EXPECTED_JOINTS]
  dadr = [m.jnt_dofadr[m.joint(n).id] for n in EXPECTED_JOINTS]
  zs, tilts = [], []
  for _ in range(int(round(seconds / m.opt.timestep))):
    tau = cfg.kp * (HOME_JOINTS - d.qpos[qadr]) - cfg.kd * d.qvel[dadr]
    d.ctrl[:] = np.clip(tau, -cfg.torque_limit, cfg.torque_limit)
    mujoco.mj_step(m, d)
    zs.append(d.qpos[2])
    tilts.append(max(abs(a) for a in _roll_pitch(d.qpos[3:7])))
  return d, np.array(zs), np.array(tilts)


def test_native_pd_hold_stands(mj_model):
  d, zs, tilts = _native_pd_hold(mj_model, 2.0)
  assert zs.min() > 0.2
  assert np.rad2deg(tilts.max()) < 5.0
  # settles near the config's documented standing height (0.262 m measured)
  assert d.qpos[2] == pytest.approx(0.262, abs=0.01)


def test_mjx_stands_under_pd_hold_for_2s(env_none, jit_reset, jit_step, nbatch):
  s = jit_reset(jax.random.split(jax.random.PRNGKey(3), nbatch))
  zeros = jnp.zeros((nbatch, 12))
  steps = int(round(2.0 / env_none.config.control_dt))
  assert steps == 80
  zmin = np.full(nbatch, np.inf)
  for _ in range(steps):
    s = jit_step(s, zeros)
    zmin = np.minimum(zmin, np.asarray(s.pipeline_state.qpos[:, 2]))
    assert np.all(np.asarray(s.done) == 0)
    assert np.all(np.asarray(s.metrics["fell"]) == 0)
  assert np.all(zmin > 0.2)
  np.testing.assert_allclose(np.asarray(s.pipeline_state.time), 2.0, atol=1e-4)
  z_end = np.asarray(s.pipeline_state.qpos[:, 2])
  np.testing.assert_allclose(z_end, 0.262, atol=0.01)


def test_mjx_matches_native_mujoco_under_pd_hold(env_none, jit_reset, jit_step, nbatch):
  """From the exact home pose, the 25 ms PD steps of MJX follow native MuJoCo (float64,
  the PD law written out here) to float32 precision (measured ~1e-7 m, ~1e-5 m/s)."""
  m = env_none.mj_model
  s = jit_reset(jax.random.split(jax.random.PRNGKey(0), nbatch))
  home = jnp.asarray(m.key_qpos[m.key("home").id], jnp.float32)
  s = s.replace(pipeline_state=s.pipeline_state.replace(qpos=jnp.tile(home, (nbatch, 1))))
  for k in range(1, 21):
    s = jit_step(s, jnp.zeros((nbatch, 12)))
    if k in (1, 20):
      d, _, _ = _native_pd_hold(m, 0.025 * k)
      for b in range(nbatch):
        np.testing.assert_allclose(np.asarray(s.pipeline_state.qpos[b]), d.qpos, atol=2e-5)
        np.testing.assert_allclose(np.asarray(s.pipeline_state.qvel[b]), d.qvel, atol=2e-3)
