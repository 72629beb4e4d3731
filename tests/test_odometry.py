"""The odometry term (EnvConfig.observe_odometry): the estimator's body velocity rotated into the
start's frame and summed at the control rate, against the reference path x = target_speed * t.

Checked against numbers derived apart from the code under test: MuJoCo's own quaternion rotation,
a torso yawed by hand, and the sum of control_dt * qvel[0:2] (R(q) R(q)^T v = v: a perfect
estimator's odometer is the rectangle rule on the world velocity) over the states the MJX env, the
native backend and the deploy Controller each went through."""
from __future__ import annotations

import dataclasses
import os
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
from eval_fixtures import make_fixture_policy, random_controller  # noqa: E402
from mjx_quad import evaluate as ev  # noqa: E402
from mjx_quad.config import DRConfig, EnvConfig  # noqa: E402
from mjx_quad.deploy.controller import Controller, ControllerError  # noqa: E402
from mjx_quad.evaluate.perturb import Perturbation  # noqa: E402
from mjx_quad.sim import faults, observation, rewards  # noqa: E402
from mjx_quad.sim.env import QuadrupedEnv  # noqa: E402

CFG = EnvConfig(obs="onboard", observe_body_vel=True, observe_odometry=True, history=1,
                observe_fault=True, fault="none")
DT = CFG.control_dt


def _qz(psi):
  return np.array([np.cos(psi / 2), 0.0, 0.0, np.sin(psi / 2)])


def test_rotate_to_world_matches_mujoco_and_a_yawed_torso_by_hand():
  rng = np.random.default_rng(0)
  for _ in range(20):
    q, v = rng.normal(size=4), rng.normal(size=3)
    q /= np.linalg.norm(q)
    want = np.zeros(3)
    mujoco.mju_rotVecQuat(want, v, q)  # R(q) v
    np.testing.assert_allclose(observation.rotate_to_world(q, v), want, atol=1e-12)
  # yawed by +90 deg, moving along its own x at 1 m/s: world +y; four steps of 25 ms: 0.1 m
  odo = np.zeros(2)
  for _ in range(4):
    odo = observation.odometry_step(odo, _qz(np.pi / 2), np.array([1.0, 0.0, 0.0]), DT)
  np.testing.assert_allclose(odo, [0.0, 0.1], atol=1e-12)
  # the term: behind the reference path by v_target * t - x_hat
  np.testing.assert_allclose(observation.odometry_term(np.array([0.03, -0.01]), 0.2, 0.25), [-0.02, -0.01],
                             atol=1e-12)


def test_config_refuses_odometry_without_the_estimator_and_path_pay_off_the_onboard_reward():
  with pytest.raises(ValueError, match="observe_odometry integrates the estimator's body velocity"):
    EnvConfig(obs="onboard", observe_odometry=True)
  with pytest.raises(ValueError, match="pay_on_path acts on the onboard reward"):
    EnvConfig(pay_on_path=True)
  names = [t[0] for t in observation.layout(CFG)]
  assert names.index("odometry") == names.index("fault_locked") + 1 and names[-1] == "history"
  assert observation.base_size(CFG) == observation.base_size(dataclasses.replace(CFG, observe_odometry=False))


def test_pay_on_path_by_hand():
  """K4 * r_Km * exp(-(dx/sx)^2 - (y/sy)^2) with dx = x - v_target t = 0.01 m, y = 0.02 m, widths
  1 cm and 2 cm: the movement incentive 25 * 0.0025 = 0.0625 times e^-2."""
  cfg = EnvConfig(obs="onboard", reward="onboard", reward_weights=(5.0, -0.2, -50.0, 25.0), pay_on_path=True,
                  track_sigma=0.01, lateral_sigma=0.02, nominal_height=0.26)
  x = rewards.RewardInputs(v_x=0.2, y=0.02, z=0.26, pitch=0.0, prev_action=jnp.zeros(12), x=0.21, t=1.0,
                           v_fwd=0.2, v_side=0.0, w_z=0.0, yaw=0.0)
  r, terms = rewards.compute(x, cfg)
  assert float(r) == pytest.approx(0.0625 * np.exp(-2.0), rel=1e-5)
  off = rewards.compute(x, dataclasses.replace(cfg, pay_on_path=False))[0]
  assert float(off) == pytest.approx(0.0625, rel=1e-5)
  # the yaw-rate weight K2 still acts on the gyro's yaw rate, not on the kernel's r_yo
  assert rewards.weighted_term("r_yo", terms) == "r_wz"


@pytest.fixture(scope="module")
def env_trajectory():
  """16 steps of the MJX env under scripted actions after a sideways kick: the states and observations."""
  env = QuadrupedEnv(CFG)
  reset, step = jax.jit(env.reset), jax.jit(env.step)
  s = reset(jax.random.PRNGKey(0))
  s = s.replace(pipeline_state=s.pipeline_state.replace(qvel=s.pipeline_state.qvel.at[0:2].set(
      jnp.array([0.3, -0.2]))))
  rng = np.random.default_rng(1)
  states = [s]
  for _ in range(16):
    s = step(s, jnp.asarray(rng.uniform(-0.3, 0.3, 12), jnp.float32))
    states.append(s)
  return env, states


def _term(env, obs, name):
  off = 0
  for n, size, *_ in env.obs_layout():
    if n == name:
      return np.asarray(obs[off:off + size], np.float64)
    off += size
  raise KeyError(name)


def test_env_odometry_sums_the_world_velocity(env_trajectory):
  env, states = env_trajectory
  odo = np.zeros(2)
  for k, s in enumerate(states):
    d = s.pipeline_state
    if k:
      odo = odo + DT * np.asarray(d.qvel[0:2], np.float64)
    want = [odo[0] - CFG.target_speed * float(d.time), odo[1]]
    np.testing.assert_allclose(_term(env, s.obs, "odometry"), want, atol=2e-6, err_msg=f"step {k}")
  # and it follows the torso: within 1 cm of the true displacement after 0.4 s of the kick
  moved = np.asarray(states[-1].pipeline_state.qpos[0:2] - states[0].pipeline_state.qpos[0:2], np.float64)
  assert np.abs(odo - moved).max() < 0.01 and np.abs(moved).max() > 0.02


def test_controller_odometry_equals_the_env_and_zeroes_at_its_start_yaw(env_trajectory, tmp_path):
  """The Controller on the env's states (IMU quaternion, a perfect estimator R^T v) builds the env's
  odometry term to 1e-5; on the same states yawed by 1.1 rad (a robot that starts facing
  elsewhere) it builds the same, since it measures from its first reading's heading."""
  env, states = env_trajectory
  path = str(tmp_path / "odometry")
  random_controller(env, path, np.random.default_rng(2), 16)
  qadr, dadr = env.robot.qpos_adr, env.robot.dof_adr
  for psi0 in (0.0, 1.1):
    c = Controller(path)
    for k, s in enumerate(states):
      qpos, qvel = np.asarray(s.pipeline_state.qpos, np.float64), np.asarray(s.pipeline_state.qvel, np.float64)
      quat = np.zeros(4)
      mujoco.mju_mulQuat(quat, _qz(psi0), qpos[3:7])
      c.step(quat=quat, gyro=qvel[3:6], joint_pos=qpos[qadr], joint_vel=qvel[dadr],
             body_vel=observation.rotate_to_body(qpos[3:7], qvel[0:3]))
      np.testing.assert_allclose(c.term("odometry"), _term(env, s.obs, "odometry"), atol=1e-5,
                                 err_msg=f"step {k}, start yaw {psi0}")
  with pytest.raises(ControllerError, match="observes the odometry"):
    c.step(gravity=[0.0, 0.0, -1.0], gyro=np.zeros(3), joint_pos=np.zeros(12), joint_vel=np.zeros(12),
           body_vel=np.zeros(3))


@pytest.fixture(scope="module")
def odometry_lp(tmp_path_factory):
  return ev.load(make_fixture_policy(str(tmp_path_factory.mktemp("odometry") / "p"), env_config=CFG))


@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_native_odometry_sums_its_own_velocity_estimate(odometry_lp, noise):
  """Native rollouts: without sensor noise the term is the rectangle rule on qvel[0:2]; with
  Playground-scale noise (0.1 m/s on the estimator) it drifts from it, by at most the noise's bound
  summed over the steps (|R v_noise|_xy <= 0.1 * sqrt(3) m/s)."""
  B, T = 2, 12
  p = Perturbation(dr=DRConfig(noise_level=noise)) if noise else None
  fault = ev.stack_faults([faults.parse("none")] * B)
  traj = ev.rollout_native(odometry_lp, ev.start_keys(0, B), fault, T, 0.05, perturbation=p, record=("obs",))
  terms = {t["name"]: (t["offset"], t["size"]) for t in odometry_lp.meta["observation"]["terms"]}
  o, n = terms["odometry"]
  got = traj["obs"][:, :, o:o + n].astype(np.float64)
  qvel = traj["qvel"]  # [B, T + 1, nv]: the state before each step's observation ... and the last
  sums = np.cumsum(DT * qvel[:, 1:T, 0:2], axis=1)
  want = np.concatenate([np.zeros((B, 1, 2)), sums], axis=1)
  want[..., 0] -= CFG.target_speed * DT * np.arange(T)
  if noise == 0.0:
    np.testing.assert_allclose(got, want, atol=1e-5)
  else:
    err = np.abs(got - want).max(axis=2)
    bound = DT * 0.1 * np.sqrt(3) * np.arange(T) + 1e-5
    assert np.all(err <= bound) and err[:, -1].max() > 1e-4


def test_native_gyro_bias_turns_the_heading_and_the_odometry_by_bias_times_t(tmp_path):
  """Perturbation.gyro_bias (native only): the heading term is the yaw of each state + s * b * t, the
  gyro's z reading is qvel[5] + s * b, and the odometer sums the world velocity turned by s * b * t
  (the rectangle rule on R_z(s b t) qvel[0:2]); s = +-1 per robot. Checked on the states the
  rollout went through, by numpy rotations written here."""
  from mjx_quad.evaluate import perturb, robustness
  cfg = dataclasses.replace(CFG, observe_heading=True)
  lp = ev.load(make_fixture_policy(str(tmp_path / "p"), env_config=cfg))
  B, T, b = 4, 12, 0.5  # a bias large enough that 0.3 s of it shows (0.15 rad)
  keys = ev.start_keys(0, B)
  fault = ev.stack_faults([faults.parse("none")] * B)
  traj = ev.rollout_native(lp, keys, fault, T, 0.05, perturbation=Perturbation(gyro_bias=b), record=("obs",))
  terms = {t["name"]: (t["offset"], t["size"], t["scale"]) for t in lp.meta["observation"]["terms"]}
  s = np.array([perturb.gyro_sign(k) for k in keys])
  assert set(s) <= {-1.0, 1.0}
  t = DT * np.arange(T)
  q = traj["qpos"][:, :T, 3:7]
  yaw = np.arctan2(2 * (q[..., 0] * q[..., 3] + q[..., 1] * q[..., 2]), 1 - 2 * (q[..., 2] ** 2 + q[..., 3] ** 2))
  psi = yaw + s[:, None] * b * t
  o, n, sc = terms["heading"]
  np.testing.assert_allclose(traj["obs"][:, :, o:o + n], np.stack([np.cos(psi), np.sin(psi)], -1) * sc, atol=1e-5)
  o, n, sc = terms["ang_vel"]
  np.testing.assert_allclose(traj["obs"][:, :, o + 2], (traj["qvel"][:, :T, 5] + s[:, None] * b) * sc, atol=1e-4)
  d = s[:, None] * b * t  # [B, T]
  v = traj["qvel"][:, :T, 0:2]
  turned = np.stack([np.cos(d) * v[..., 0] - np.sin(d) * v[..., 1], np.sin(d) * v[..., 0] + np.cos(d) * v[..., 1]], -1)
  want = np.concatenate([np.zeros((B, 1, 2)), np.cumsum(DT * turned[:, 1:], axis=1)], axis=1)
  want[..., 0] -= CFG.target_speed * t
  o, n, sc = terms["odometry"]
  np.testing.assert_allclose(traj["obs"][:, :, o:o + n], want * sc, atol=1e-5)
  # the switch: native only, round-trips, parsed ad hoc, refused when negative
  p = Perturbation(gyro_bias=0.01)
  assert p.native_only and Perturbation.from_dict(p.to_dict()) == p
  v = robustness.parse_variant("gyro_bias=0.01")
  assert v.perturbation == p and robustness.definition(v) == "gyro_bias=0.01"
  with pytest.raises(ValueError, match="gyro_bias must be a finite rate >= 0"):
    Perturbation(gyro_bias=-0.01)
