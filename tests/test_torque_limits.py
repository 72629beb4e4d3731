"""Actuators as the robot has them: one torque limit per joint (from a spec's list or its
servos' per-joint force ranges) and the optional torque-speed limit, in the MJX env, the export
and the native backend (each against hand-computed clips)."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.config import EnvConfig
from mjx_quad.sim import robot, robot_spec

LIMITS = (23.7, 23.7, 35.55) * 4  # Menagerie Go1's abduction, hip and knee limits


@pytest.fixture(scope="module")
def limited_env():
  from mjx_quad.sim.env import QuadrupedEnv
  return QuadrupedEnv(EnvConfig(fault="none", torque_limits=LIMITS, torque_speed=(10.0, 30.0)))


def test_spec_takes_a_list_of_limits(tmp_path):
  d = json.load(open(os.path.join(robot.MODEL_DIR, "quadruped.json")))
  d["mjcf"] = os.path.join(robot.MODEL_DIR, "quadruped.xml")
  d["torque_limit"] = list(LIMITS)
  p = tmp_path / "spec.json"
  p.write_text(json.dumps(d))
  assert robot_spec.load(str(p)).torque_limit == LIMITS
  from mjx_quad.sim import world
  cfg = world.effective_config(EnvConfig(robot=str(p)), world.build(robot_spec.load(str(p))))
  assert cfg.torque_limits == LIMITS and cfg.torque_limit == 35.55
  d["torque_limit"] = [25.0] * 11
  p.write_text(json.dumps(d))
  with pytest.raises(ValueError, match="12 positive numbers"):
    robot_spec.load(str(p))


def test_config_refuses_bad_limits():
  with pytest.raises(ValueError, match="torque_limits must be 12 positive"):
    EnvConfig(torque_limits=(25.0,) * 12 + (1.0,))
  with pytest.raises(ValueError, match="torque_speed"):
    EnvConfig(torque_speed=(30.0, 10.0))


def test_each_joint_clips_at_its_own_limit(limited_env):
  st = jax.jit(limited_env.reset)(jax.random.PRNGKey(0))
  data = st.pipeline_state
  a = jnp.asarray([1.0, -1.0] * 6)  # a full-range target: the PD torque far beyond every limit
  tau = np.asarray(limited_env.torque(data, a, st.info["fault"]))
  np.testing.assert_allclose(np.abs(tau), LIMITS, rtol=1e-6)  # qvel = 0: the full limit
  # |dq| = 20 rad/s, halfway from w_knee 10 to w_max 30: half of each limit; 35 rad/s: none
  for speed, share in ((20.0, 0.5), (35.0, 0.0), (5.0, 1.0)):
    qvel = data.qvel.at[limited_env._dadr].set(-speed * a)  # damping adds to the push: saturated
    tau = np.asarray(limited_env.torque(data.replace(qvel=qvel), a, st.info["fault"]))
    np.testing.assert_allclose(np.abs(tau), share * np.asarray(LIMITS), rtol=1e-5, atol=1e-5)


def test_export_and_native_carry_the_limits(limited_env, tmp_path):
  from mjx_quad.agent.networks import Actor
  from mjx_quad.deploy import export
  from mjx_quad.evaluate.rollout_mjx import load
  from mjx_quad.evaluate.rollout_native import NativeRobot
  actor = Actor(hidden=(8,), action_dim=12)
  params = actor.init(jax.random.PRNGKey(1), jnp.zeros(limited_env.observation_size))
  path = str(tmp_path / "policy")
  export.save_policy(path, params, env=limited_env)
  meta = json.load(open(os.path.join(path, "policy.json")))
  assert meta["action"]["torque_limit"] == list(LIMITS) and meta["action"]["torque_speed"] == [10.0, 30.0]
  nr = NativeRobot(load(path))

  class D:  # the two fields NativeRobot.torque reads
    qpos = np.asarray(limited_env._home_qpos, np.float64)
    qvel = np.zeros(limited_env.mj_model.nv)
  a = np.asarray([1.0, -1.0] * 6)
  np.testing.assert_allclose(np.abs(nr.torque(D, a)), LIMITS, rtol=1e-9)
  D.qvel[nr.dadr] = -20.0 * a
  np.testing.assert_allclose(np.abs(nr.torque(D, a)), 0.5 * np.asarray(LIMITS), rtol=1e-9)
