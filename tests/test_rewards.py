"""Rewards against hand computations: the pure functions on chosen numbers, then the
env's reward after real MJX steps, recomputed from state.pipeline_state."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mjx_quad.sim import rewards
from mjx_quad.config import EnvConfig
from mjx_quad.sim.env import quat_to_rpy

K = (1.0, -20.0, -50.0, 25.0)


def _inputs(v_x=0.5, y=0.1, z=0.3, pitch=0.2, a=0.5):
  return rewards.RewardInputs(v_x=jnp.float32(v_x), y=jnp.float32(y), z=jnp.float32(z),
                              pitch=jnp.float32(pitch), prev_action=jnp.full(12, a, jnp.float32))


def _pitch_scipy(quat_wxyz):
  w, x, y, z = np.asarray(quat_wxyz, np.float64)
  yaw, pitch, roll = Rotation.from_quat([x, y, z, w]).as_euler("ZYX")
  return pitch


def test_seed_terms_by_hand():
  cfg = EnvConfig()  # v_target 0.2, z_nom 0.26, Ts 0.025, Tf = 400 * 0.025 = 10 s
  x = _inputs()
  total, terms = rewards.seed(x, cfg)
  assert float(terms["r_v"]) == pytest.approx(-(0.5 - 0.2) ** 2, abs=1e-6)  # -0.09
  assert float(terms["r_yo"]) == pytest.approx(0.01, abs=1e-7)
  assert float(terms["r_Fs"]) == pytest.approx(0.04 ** 2, abs=1e-7)  # 0.0016
  assert float(terms["r_Km"]) == pytest.approx(0.025 / 10.0, abs=1e-9)  # 0.0025
  # 1*(-0.09) - 20*0.01 - 50*0.0016 + 25*0.0025 = -0.3075
  assert float(total) == pytest.approx(-0.3075, abs=1e-6)
  assert set(terms) == {"r_v", "r_yo", "r_Fs", "r_Km"}
  assert float(rewards.compute(x, cfg)[0]) == pytest.approx(-0.3075, abs=1e-6)


def test_seed_custom_weights_and_episode_length():
  cfg = EnvConfig(reward_weights=(2.0, -1.0, -3.0, 10.0), episode_steps=10, target_speed=0.0)
  total, terms = rewards.seed(_inputs(v_x=-0.1, y=-0.2, z=0.2), cfg)
  r_v, r_yo, r_Fs, r_Km = -0.01, 0.04, 0.06 ** 2, 0.1
  assert float(terms["r_Km"]) == pytest.approx(r_Km)
  assert float(total) == pytest.approx(2 * r_v - 1 * r_yo - 3 * r_Fs + 10 * r_Km, abs=1e-6)


def test_max_episode_return():
  assert rewards.max_episode_return(EnvConfig()) == pytest.approx(25.0)
  assert rewards.max_episode_return(EnvConfig(episode_steps=10)) == pytest.approx(25.0)
  # walking exactly at v_target on the line at z_nom for a whole episode earns exactly that
  cfg = EnvConfig(episode_steps=10)
  x = _inputs(v_x=cfg.target_speed, y=0.0, z=cfg.nominal_height)
  assert 10 * float(rewards.seed(x, cfg)[0]) == pytest.approx(25.0, abs=1e-5)


def test_track_by_hand():
  # at t = 2 s the reference is x = 0.2 * 2 = 0.4 m; the robot 2 cm behind it
  x = _inputs()._replace(x=jnp.float32(0.38), t=jnp.float32(2.0))
  seed_total, _ = rewards.seed(x, EnvConfig())
  for sigma in (0.05, 0.02):
    cfg = EnvConfig(reward="track", track_sigma=sigma)
    total, terms = rewards.track(x, cfg)
    expect = np.exp(-(0.02 / sigma) ** 2)  # 0.852 (5 cm kernel), e^-1 (2 cm)
    assert float(terms["r_track"]) == pytest.approx(expect, rel=1e-5)
    # only the movement incentive K4 * r_Km = 25 * 0.0025 is scaled by the kernel
    assert float(total) == pytest.approx(float(seed_total) - 0.0625 * (1 - expect), abs=1e-6)
  # the sway term, off by default, adds K5 * v_y^2: 0.1 m/s sideways at K5 = -5 costs 0.05
  sway = x._replace(v_y=jnp.float32(0.1))
  base, _ = rewards.track(sway, EnvConfig(reward="track"))
  assert float(base) == pytest.approx(float(rewards.track(x, EnvConfig(reward="track"))[0]), abs=1e-7)
  total, terms = rewards.track(sway, EnvConfig(reward="track", sway_weight=-5.0))
  assert float(terms["r_vy"]) == pytest.approx(0.01, rel=1e-5)
  assert float(total) == pytest.approx(float(base) - 0.05, abs=1e-6)
  # the offset term, off by default, adds K6 * |y|: 10 mm off the line at K6 = -1 costs 0.01 on
  # either side (K2 * y^2 alone: 20 * 1e-4 = 0.002)
  on_line, _ = rewards.track(x._replace(y=jnp.float32(0.0)), EnvConfig(reward="track"))
  for y in (0.01, -0.01):
    off = x._replace(y=jnp.float32(y))
    base, _ = rewards.track(off, EnvConfig(reward="track"))
    assert float(base) == pytest.approx(float(on_line) - 0.002, abs=1e-6)
    total, terms = rewards.track(off, EnvConfig(reward="track", offset_weight=-1.0))
    assert float(terms["r_ya"]) == pytest.approx(0.01, rel=1e-5)
    assert float(total) == pytest.approx(float(base) - 0.01, abs=1e-6)
  # the kernel in y, off by default: 2 cm behind (5-cm kernel) and 1 cm off the line under a 1-cm
  # lateral kernel pays exp(-0.16 - 1) = 0.313 of the incentive; without it y leaves r_track alone
  off = x._replace(y=jnp.float32(0.01))
  assert float(rewards.track(off, EnvConfig(reward="track"))[1]["r_track"]) == pytest.approx(
      np.exp(-0.16), rel=1e-5)
  total, terms = rewards.track(off, EnvConfig(reward="track", lateral_sigma=0.01))
  assert float(terms["r_track"]) == pytest.approx(np.exp(-0.16 - 1.0), rel=1e-5)
  base, _ = rewards.track(off, EnvConfig(reward="track"))
  assert float(total) == pytest.approx(float(base) - 0.0625 * (np.exp(-0.16) - np.exp(-1.16)), abs=1e-6)
  with pytest.raises(ValueError, match="track_sigma"):
    EnvConfig(track_sigma=0.0)
  with pytest.raises(ValueError, match="lateral_sigma.*-0.01"):
    EnvConfig(lateral_sigma=-0.01)


def test_onboard_by_hand_in_the_heading_frame(env_none):
  """A torso turned 90 deg left (yaw pi/2), moving along world +y at 0.3 m/s and world -x at 0.1 m/s,
  yawing at 0.4 rad/s: along its heading it goes 0.3 m/s, sideways (to its left, yaw-frame +y)
  0.1 m/s; world y and x play no part."""
  import types
  cfg = EnvConfig(reward="onboard", reward_weights=(5.0, -0.5, -50.0, 25.0), sway_weight=-5.0)
  h = np.pi / 4  # quaternion (cos(yaw/2), 0, 0, sin(yaw/2)) for yaw = pi/2
  qpos = jnp.zeros(19).at[0:3].set(jnp.array([3.0, -2.0, 0.3])).at[3:7].set(jnp.array([np.cos(h), 0, 0, np.sin(h)]))
  qvel = jnp.zeros(18).at[0:2].set(jnp.array([-0.1, 0.3])).at[5].set(0.4)
  x = env_none._reward_inputs(types.SimpleNamespace(qpos=qpos, qvel=qvel, time=jnp.float32(1.0)), jnp.zeros(12))
  assert float(x.v_fwd) == pytest.approx(0.3, abs=1e-6) and float(x.v_side) == pytest.approx(0.1, abs=1e-6)
  total, terms = rewards.compute(x, cfg)
  hand = {"r_vh": -(0.3 - 0.2) ** 2, "r_wz": 0.16, "r_Fs": 0.04 ** 2, "r_Km": 0.0025, "r_vs": 0.01,
          "r_hd": 1.0}
  assert set(terms) == set(hand)
  for k, v in hand.items():
    assert float(terms[k]) == pytest.approx(v, abs=1e-6), k
  # 5*(-0.01) - 0.5*0.16 - 50*0.0016 + 25*0.0025 - 5*0.01 = -0.05 - 0.08 - 0.08 + 0.0625 - 0.05
  assert float(total) == pytest.approx(-0.1975, abs=1e-6)
  # with the heading term: K7 = -0.1 on 1 - cos(pi/2) = 1
  import dataclasses
  with_heading = rewards.compute(x, dataclasses.replace(cfg, heading_weight=-0.1))[0]
  assert float(with_heading) == pytest.approx(-0.1975 - 0.1, abs=1e-5)
  # a learner's K1 / K2 / K5 act on the terms that share their weights
  assert rewards.weighted_term("r_yo", terms) == "r_wz" and rewards.weighted_term("r_v", terms) == "r_vh"
  assert rewards.weighted_term("r_dx", terms) is None


def test_matlab_by_hand():
  cfg = EnvConfig(reward="matlab")
  total, terms = rewards.matlab(_inputs(), cfg)
  # v_x + 25*Ts/Tf - 50*(z - z_nom)^2 - 20*pitch^2 - 0.02*sum(u^2)
  exp = {"m_vx": 0.5, "m_alive": 0.0625, "m_height": -0.08, "m_pitch": -0.8, "m_effort": -0.06}
  for k, v in exp.items():
    assert float(terms[k]) == pytest.approx(v, abs=1e-6), k
  assert float(total) == pytest.approx(sum(exp.values()), abs=1e-6)  # -0.3775
  assert float(rewards.compute(_inputs(), cfg)[0]) == pytest.approx(-0.3775, abs=1e-6)


def test_quat_to_rpy_matches_scipy():
  rng = np.random.default_rng(0)
  for _ in range(50):
    # keep |pitch| < 90 deg so that the ZYX angles are unique
    ypr = rng.uniform([-np.pi, -1.4, -np.pi], [np.pi, 1.4, np.pi])
    xyzw = Rotation.from_euler("ZYX", ypr).as_quat()
    wxyz = np.array([xyzw[3], *xyzw[:3]], np.float32)
    rpy = np.asarray(quat_to_rpy(jnp.asarray(wxyz)))
    np.testing.assert_allclose(rpy, ypr[::-1], atol=2e-4)
    assert _pitch_scipy(wxyz) == pytest.approx(ypr[1], abs=1e-5)


def test_seed_reward_of_an_env_step(env_none, jit_reset, jit_step, random_actions, rollout, nbatch):
  cfg = env_none.config
  assert cfg.reward == "seed" and tuple(cfg.reward_weights) == K
  s = jit_reset(jax.random.split(jax.random.PRNGKey(7), nbatch))
  acts = 0.5 * random_actions(3, 6)
  traj = rollout(jit_step, s, acts)
  checked_y = 0
  for st in traj:
    d = st.pipeline_state
    vx = np.asarray(d.qvel[:, 0], np.float64)
    y = np.asarray(d.qpos[:, 1], np.float64)
    z = np.asarray(d.qpos[:, 2], np.float64)
    r_v = -(vx - 0.2) ** 2
    r_yo = y ** 2
    r_Fs = (z - 0.26) ** 2
    r_Km = 0.025 / (400 * 0.025)
    np.testing.assert_allclose(np.asarray(st.metrics["r_v"]), r_v, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(np.asarray(st.metrics["r_yo"]), r_yo, rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(np.asarray(st.metrics["r_Fs"]), r_Fs, rtol=1e-4, atol=1e-10)
    np.testing.assert_allclose(np.asarray(st.metrics["r_Km"]), r_Km, rtol=1e-6)
    total = 1 * r_v - 20 * r_yo - 50 * r_Fs + 25 * r_Km
    np.testing.assert_allclose(np.asarray(st.reward), total, rtol=1e-5, atol=1e-6)
    checked_y += int(np.all(np.abs(y) > 1e-6))
    assert np.all(np.asarray(st.done) == 0)
  assert checked_y > 0  # the lateral term was non-trivial


@pytest.mark.slow  # own MJX compile (the torque/matlab env, ~15-30 s)
def test_matlab_reward_of_an_env_step(env_torque_matlab, jit_reset_tm, jit_step_tm, random_actions, rollout,
                                      nbatch):
  cfg = env_torque_matlab.config
  assert cfg.reward == "matlab"
  s = jit_reset_tm(jax.random.split(jax.random.PRNGKey(8), nbatch))
  acts = 1.5 * random_actions(4, 4)  # beyond [-1, 1]: the step clips before it acts and rewards
  traj = rollout(jit_step_tm, s, acts)
  max_pitch = 0.0
  for a, st in zip(acts, traj):
    d = st.pipeline_state
    u = np.clip(a.astype(np.float64), -1, 1)
    for b in range(nbatch):
      vx = float(d.qvel[b, 0])
      z = float(d.qpos[b, 2])
      pitch = _pitch_scipy(np.asarray(d.qpos[b, 3:7]))
      max_pitch = max(max_pitch, abs(pitch))
      terms = {"m_vx": vx, "m_alive": 25 * 0.025 / 10.0, "m_height": -50 * (z - 0.26) ** 2,
               "m_pitch": -20 * pitch ** 2, "m_effort": -0.02 * float(np.sum(u[b] ** 2))}
      for k, v in terms.items():
        assert float(st.metrics[k][b]) == pytest.approx(v, rel=1e-4, abs=1e-6), k
      assert float(st.reward[b]) == pytest.approx(sum(terms.values()), rel=1e-4, abs=1e-5)
      np.testing.assert_allclose(np.asarray(st.obs[b, 36:48]), u[b], atol=1e-7)  # prev_action in obs
  assert max_pitch > 1e-3  # the pitch term was non-trivial
