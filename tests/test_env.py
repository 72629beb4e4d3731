"""QuadrupedEnv / AutoReset: control law and torque limit, termination vs truncation,
auto-reset bookkeeping, determinism, NaN containment and bad input."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.sim import faults
from mjx_quad.config import EnvConfig
from mjx_quad.sim.env import QuadrupedEnv

HOME_QPOS = np.array([0, 0, 0.283, 1, 0, 0, 0] + [0.0, 0.9, -1.8] * 4)
HOME_JOINTS = HOME_QPOS[7:]
KP, KD, TAU_MAX = 60.0, 1.5, 25.0
RANGE = np.deg2rad(45.0)
H = 0.005  # physics timestep of the MJCF
UPSIDE_DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # 180 deg about x (w, x, y, z)
BASE_INFO = ("fault", "prev_action", "lock_q", "rng", "truncation")


def _keys(seed, n):
  return jax.random.split(jax.random.PRNGKey(seed), n)


def _np(x):
  return np.asarray(x, np.float64)


def _set_qpos(state, rows):
  """state with pipeline_state.qpos[b] replaced for each {b: qpos}."""
  qpos = state.pipeline_state.qpos
  for b, q in rows.items():
    qpos = qpos.at[b].set(jnp.asarray(q, jnp.float32))
  return state.replace(pipeline_state=state.pipeline_state.replace(qpos=qpos))


def _prev_joint_state(d, env):
  """(q, dq) at the start of the last substep, by hand from the Euler update
  dq' = dq + h*qacc, q' = q + h*dq' (eulerdamp disabled), for the 12 hinge dofs."""
  qa, da = env.robot.qpos_adr, env.robot.dof_adr
  dq_new = _np(d.qvel)[:, da]
  dq = dq_new - H * _np(d.qacc)[:, da]
  q = _np(d.qpos)[:, qa] - H * dq_new
  return q, dq


# ============================================================================
# observation at reset
# ============================================================================
def test_reset_observation_by_hand(env_none, jit_reset, nbatch):
  assert env_none.observation_size == 72 and env_none.action_size == 12
  assert env_none.substeps == 5 and env_none.dt == pytest.approx(0.025)
  s = jit_reset(_keys(0, nbatch))
  obs = _np(s.obs)
  assert obs.shape == (nbatch, 72)
  np.testing.assert_allclose(obs[:, 0], 0.283, atol=1e-7)  # height
  np.testing.assert_allclose(obs[:, 1], 0.0)  # lateral
  np.testing.assert_allclose(obs[:, 2:6], np.tile([1, 0, 0, 0], (nbatch, 1)))
  np.testing.assert_allclose(obs[:, 6:12], 0.0)  # lin/ang vel
  jp = obs[:, 12:24]
  assert np.all(np.abs(jp) <= 0.05 + 1e-7) and np.all(np.abs(jp) > 0)  # +-init_noise around home
  np.testing.assert_allclose(_np(s.pipeline_state.qpos)[:, 7:] - HOME_JOINTS, jp, atol=1e-6)
  np.testing.assert_allclose(obs[:, 24:], 0.0)  # joint vel, prev action, no fault flags
  assert np.all(_np(s.pipeline_state.time) == 0) and np.all(_np(s.done) == 0)


# ============================================================================
# control: torque limit, direct torque, PD law
# ============================================================================
def test_torque_limit_holds_and_is_reached_at_full_action(env_none, jit_reset, jit_step, nbatch):
  s = jit_reset(_keys(1, nbatch))
  a = np.ones((nbatch, 12), np.float32)
  a[nbatch // 2:] = -1.0
  # the -1 robots start bent the other way (joints at home + 0.6 rad, inside the ranges), so
  # that their PD error is still large at the last substep of the step
  q = _np(s.pipeline_state.qpos)
  s = _set_qpos(s, {b: np.concatenate([q[b, :7], HOME_JOINTS + 0.6]) for b in range(nbatch // 2, nbatch)})
  dadr = env_none.robot.dof_adr
  reached = np.zeros(nbatch)
  for _ in range(4):
    s = jit_step(s, jnp.asarray(a))
    f = _np(s.pipeline_state.qfrc_actuator)
    ctrl = _np(s.pipeline_state.ctrl)
    assert np.all(np.abs(f[:, dadr]) <= TAU_MAX + 1e-5)
    assert np.all(np.abs(ctrl) <= TAU_MAX + 1e-5)  # the env's own clip (ctrlrange would hide it)
    np.testing.assert_array_equal(f[:, :6], 0.0)  # no motor on the free-floating base
    reached = np.maximum(reached, np.max(np.sign(a[:, :1]) * f[:, dadr], axis=1))
  # reached (on the first step, far from the +-45 deg targets): every robot has a joint
  # at the limit, with the sign of its action
  np.testing.assert_allclose(reached, TAU_MAX, atol=1e-4)


@pytest.mark.slow  # own MJX compile (~15-30 s on 2 CPU cores)
def test_torque_mode_gives_action_times_limit(env_torque_matlab, jit_reset_tm, jit_step_tm, random_actions,
                                              nbatch):
  assert env_torque_matlab.config.control_mode == "torque"
  dadr, act = env_torque_matlab.robot.dof_adr, env_torque_matlab.robot.actuator_id
  s = jit_reset_tm(_keys(2, nbatch))
  acts = random_actions(5, 3)
  acts[1, 0, :3] = [1.7, -3.0, np.nan]  # out of range -> clipped; NaN -> 0
  for a in acts:
    s = jit_step_tm(s, jnp.asarray(a))
    exp = np.clip(np.nan_to_num(a.astype(np.float64)), -1, 1) * 25.0
    np.testing.assert_allclose(_np(s.pipeline_state.qfrc_actuator)[:, dadr], exp, atol=1e-5)
    np.testing.assert_allclose(_np(s.pipeline_state.ctrl)[:, act], exp, atol=1e-5)


def test_pd_torque_by_hand_from_the_data(env_none, jit_reset, jit_step, random_actions, nbatch):
  s = jit_reset(_keys(3, nbatch))
  acts = random_actions(6, 5)
  dadr = env_none.robot.dof_adr
  clipped = 0
  for a in acts:
    s = jit_step(s, jnp.asarray(a))
    q, dq = _prev_joint_state(s.pipeline_state, env_none)
    raw = KP * (HOME_JOINTS + a * RANGE - q) - KD * dq
    exp = np.clip(raw, -TAU_MAX, TAU_MAX)
    np.testing.assert_allclose(_np(s.pipeline_state.qfrc_actuator)[:, dadr], exp, atol=2e-3)
    clipped += int(np.sum(np.abs(raw) > TAU_MAX + 0.1))
  assert clipped > 0  # both the linear and the clipped branch were exercised


def test_pd_torque_function_by_hand(jit_torque, data_single):
  rng = np.random.default_rng(0)
  d = data_single.replace(qvel=data_single.qvel.at[6:].set(jnp.asarray(rng.normal(0, 3, 12), jnp.float32)))
  a = rng.uniform(-1, 1, 12).astype(np.float32)
  tau = _np(jit_torque(d, jnp.asarray(a), faults.healthy()))
  q, dq = _np(d.qpos)[7:], _np(d.qvel)[6:]
  raw = KP * (HOME_JOINTS + a * RANGE - q) - KD * dq
  np.testing.assert_allclose(tau, np.clip(raw, -TAU_MAX, TAU_MAX), atol=1e-4)
  assert np.any(np.abs(raw) > TAU_MAX) and np.any(np.abs(raw) < TAU_MAX)


# ============================================================================
# termination vs truncation
# ============================================================================
def test_fallen_robots_terminate_not_truncate(jit_reset, jit_step, nbatch):
  s = jit_reset(_keys(5, nbatch))
  q = _np(s.pipeline_state.qpos)
  upside = q[0].copy(); upside[3:7] = UPSIDE_DOWN
  low = q[1].copy(); low[2] = 0.10  # upright, below min_height 0.15
  low_upside = q[2].copy(); low_upside[2] = 0.05; low_upside[3:7] = UPSIDE_DOWN
  s = _set_qpos(s, {0: upside, 1: low, 2: low_upside})
  s = jit_step(s, jnp.zeros((nbatch, 12)))
  np.testing.assert_array_equal(_np(s.done), [1, 1, 1, 0])
  np.testing.assert_array_equal(_np(s.info["truncation"]), 0)
  np.testing.assert_array_equal(_np(s.metrics["fell"]), [1, 1, 1, 0])
  np.testing.assert_array_equal(_np(s.metrics["nonfinite"]), 0)
  assert _np(s.pipeline_state.qpos)[1, 2] < 0.15


def test_tilted_robot_terminates(jit_reset, jit_step, nbatch):
  s = jit_reset(_keys(6, nbatch))
  q = _np(s.pipeline_state.qpos)
  rows = {}
  for b, (axis, deg) in enumerate([(0, 70), (1, 70), (0, 30), (1, -30)]):
    th = np.deg2rad(deg) / 2
    quat = np.zeros(4); quat[0] = np.cos(th); quat[1 + axis] = np.sin(th)
    qb = q[b].copy(); qb[3:7] = quat; qb[2] = 0.4
    rows[b] = qb
  s = jit_step(_set_qpos(s, rows), jnp.zeros((nbatch, 12)))
  np.testing.assert_array_equal(_np(s.done), [1, 1, 0, 0])  # past 60 deg of roll / pitch
  np.testing.assert_array_equal(_np(s.info["truncation"]), 0)


@pytest.mark.slow  # own MJX compile (~15-30 s on 2 CPU cores)
def test_truncation_at_episode_steps_and_auto_reset(env_auto10, jit_auto_reset, jit_auto_step, jit_step, nbatch):
  cfg = env_auto10.env.config
  assert cfg.episode_steps == 10
  s0 = jit_auto_reset(_keys(7, nbatch))
  zeros = jnp.zeros((nbatch, 12))
  s, rewards_sum = s0, np.zeros(nbatch)
  for k in range(1, 11):
    s = jit_auto_step(s, zeros)
    rewards_sum += _np(s.reward)
    if k < 10:
      np.testing.assert_array_equal(_np(s.done), 0)
      np.testing.assert_array_equal(_np(s.info["truncation"]), 0)
      np.testing.assert_allclose(_np(s.info["episode_length"]), k)
  # step 10: done by the time limit, standing (not fallen)
  np.testing.assert_array_equal(_np(s.done), 1)
  np.testing.assert_array_equal(_np(s.info["truncation"]), 1)
  np.testing.assert_array_equal(_np(s.metrics["fell"]), 0)
  np.testing.assert_allclose(_np(s.info["done_length"]), 10)
  np.testing.assert_allclose(_np(s.info["done_return"]), rewards_sum, rtol=1e-5, atol=1e-6)
  np.testing.assert_allclose(_np(s.info["episode_return"]), 0)
  np.testing.assert_allclose(_np(s.info["episode_length"]), 0)

  # final_obs = the real last observation: the same robots stepped 10 times without
  # AutoReset (the healthy 400-step env: same physics and observation)
  base = s0.replace(info={k: s0.info[k] for k in BASE_INFO})
  for _ in range(10):
    base = jit_step(base, zeros)
  np.testing.assert_array_equal(_np(base.done), 0)
  fin = _np(s.info["final_obs"])
  np.testing.assert_allclose(fin, _np(base.obs), atol=1e-5)
  assert np.all(fin[:, 0] > 0.2)
  # the reward of step 10 is that of the real last state (r_Km = Ts / Tf = 1/10 here)
  vx, y, z = fin[:, 6], fin[:, 1], fin[:, 0]
  exp = -(vx - 0.2) ** 2 - 20 * y ** 2 - 50 * (z - 0.26) ** 2 + 25 * 0.1
  np.testing.assert_allclose(_np(s.reward), exp, rtol=1e-5, atol=1e-6)

  # obs after the step is a fresh reset (home height, at rest, t = 0)
  obs = _np(s.obs)
  np.testing.assert_allclose(obs[:, 0], 0.283, atol=1e-7)
  np.testing.assert_allclose(obs[:, 2:6], np.tile([1, 0, 0, 0], (nbatch, 1)))
  np.testing.assert_allclose(obs[:, 6:12], 0.0)
  assert np.all(np.abs(obs[:, 12:24]) <= 0.05 + 1e-7)
  np.testing.assert_allclose(obs[:, 24:], 0.0)
  assert np.all(_np(s.pipeline_state.time) == 0)
  np.testing.assert_allclose(_np(s.pipeline_state.qvel), 0.0)
  assert not np.allclose(obs, fin)

  # and the next episode runs on from there
  s = jit_auto_step(s, zeros)
  np.testing.assert_array_equal(_np(s.done), 0)
  np.testing.assert_allclose(_np(s.info["episode_length"]), 1)
  np.testing.assert_allclose(_np(s.info["episode_return"]), _np(s.reward), rtol=1e-6)
  np.testing.assert_allclose(_np(s.pipeline_state.time), 0.025, atol=1e-6)


@pytest.mark.slow  # own MJX compile (~15-30 s on 2 CPU cores)
def test_auto_reset_after_termination(jit_auto_reset, jit_auto_step, nbatch):
  s = jit_auto_reset(_keys(8, nbatch))
  q = _np(s.pipeline_state.qpos)[0].copy()
  q[3:7] = UPSIDE_DOWN
  s = _set_qpos(s, {0: q})
  s = jit_auto_step(s, jnp.zeros((nbatch, 12)))
  np.testing.assert_array_equal(_np(s.done), [1, 0, 0, 0])
  np.testing.assert_array_equal(_np(s.info["truncation"]), 0)
  np.testing.assert_allclose(_np(s.info["done_length"]), [1, 0, 0, 0])
  np.testing.assert_allclose(_np(s.info["done_return"])[0], _np(s.reward)[0], rtol=1e-6)
  np.testing.assert_allclose(_np(s.pipeline_state.qpos)[0, 3:7], [1, 0, 0, 0])  # reset upright
  assert abs(_np(s.info["final_obs"])[0, 3]) > 0.9  # the real last obs: still upside down (quat x)


# ============================================================================
# determinism
# ============================================================================
def test_same_key_same_result_different_key_differs(jit_reset, jit_step, random_actions, nbatch):
  acts = random_actions(9, 3)

  def run(seed):
    s = jit_reset(_keys(seed, nbatch))
    for a in acts:
      s = jit_step(s, jnp.asarray(a))
    return s

  a, b, c = run(10), run(10), run(11)
  for x, y in [(a.obs, b.obs), (a.pipeline_state.qpos, b.pipeline_state.qpos),
               (a.pipeline_state.qvel, b.pipeline_state.qvel), (a.reward, b.reward), (a.info["rng"], b.info["rng"])]:
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  assert not np.allclose(_np(a.obs), _np(c.obs))
  assert not np.array_equal(np.asarray(a.info["rng"]), np.asarray(c.info["rng"]))


def test_same_key_same_reset_unjitted(env_none):
  a = env_none.reset(jax.random.PRNGKey(12))
  b = env_none.reset(jax.random.PRNGKey(12))
  c = env_none.reset(jax.random.PRNGKey(13))
  np.testing.assert_array_equal(np.asarray(a.obs), np.asarray(b.obs))
  assert not np.array_equal(np.asarray(a.obs), np.asarray(c.obs))


def test_random_fault_spec_same_key_same_faults(jit_reset_random):
  a, b, c = (jit_reset_random(_keys(s, 256)).info["fault"] for s in (1, 1, 2))
  for k in ("free", "locked", "onset_s"):
    np.testing.assert_array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(b, k)))
  assert not all(np.array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(c, k))) for k in ("free", "locked"))


# ============================================================================
# NaN containment
# ============================================================================
def _with_nan_qvel(state, b):
  d = state.pipeline_state
  return state.replace(pipeline_state=d.replace(qvel=d.qvel.at[b].set(jnp.nan)))


def test_nan_robot_is_contained(jit_reset, jit_step, random_actions, nbatch):
  s0 = jit_reset(_keys(14, nbatch))
  acts = jnp.asarray(random_actions(15, 1)[0])
  bad = 1
  ref = jit_step(s0, acts)
  s = jit_step(_with_nan_qvel(s0, bad), acts)
  ok = [b for b in range(nbatch) if b != bad]
  assert not np.all(np.isfinite(_np(s.pipeline_state.qpos)[bad]))  # the physics did blow up
  np.testing.assert_array_equal(_np(s.done)[bad], 1)
  np.testing.assert_array_equal(_np(s.info["truncation"]), 0)
  np.testing.assert_array_equal(_np(s.metrics["nonfinite"]), [1.0 if b == bad else 0.0 for b in range(nbatch)])
  np.testing.assert_array_equal(_np(s.metrics["fell"])[bad], 0)
  np.testing.assert_array_equal(_np(s.obs)[bad], 0.0)
  assert np.isfinite(_np(s.reward)).all() and np.isfinite(_np(s.obs)).all()
  for k, v in s.metrics.items():
    assert np.isfinite(_np(v)).all(), k
  # the other robots are finite and exactly as if the NaN robot had been fine
  for x, y in [(s.pipeline_state.qpos, ref.pipeline_state.qpos), (s.pipeline_state.qvel, ref.pipeline_state.qvel),
               (s.obs, ref.obs), (s.reward, ref.reward), (s.done, ref.done)]:
    x, y = _np(x)[ok], _np(y)[ok]
    assert np.isfinite(x).all()
    np.testing.assert_allclose(x, y, rtol=0, atol=1e-6)


@pytest.mark.slow  # own MJX compile (~15-30 s on 2 CPU cores)
def test_nan_robot_is_auto_reset(jit_auto_reset, jit_auto_step, random_actions, nbatch):
  s0 = jit_auto_reset(_keys(16, nbatch))
  acts = jnp.asarray(0.3 * random_actions(17, 1)[0])
  bad = 2
  ref = jit_auto_step(s0, acts)
  s = jit_auto_step(_with_nan_qvel(s0, bad), acts)
  ok = [b for b in range(nbatch) if b != bad]
  np.testing.assert_array_equal(_np(s.done), [1.0 if b == bad else 0.0 for b in range(nbatch)])
  np.testing.assert_array_equal(_np(s.metrics["nonfinite"])[bad], 1)
  for leaf in jax.tree.leaves(s.pipeline_state):
    if jnp.issubdtype(leaf.dtype, jnp.floating):
      assert np.isfinite(np.asarray(leaf)).all()
  assert np.isfinite(_np(s.obs)).all() and np.isfinite(_np(s.info["final_obs"])).all()
  assert np.isfinite(_np(s.info["done_return"])).all() and np.isfinite(_np(s.info["episode_return"])).all()
  assert float(s.pipeline_state.time[bad]) == 0.0
  np.testing.assert_allclose(_np(s.obs)[bad, 0], 0.283, atol=1e-7)  # a fresh standing robot
  np.testing.assert_allclose(_np(s.pipeline_state.qpos)[ok], _np(ref.pipeline_state.qpos)[ok], rtol=0, atol=1e-6)
  # and it keeps going
  s = jit_auto_step(s, acts)
  assert np.isfinite(_np(s.pipeline_state.qpos)).all()
  np.testing.assert_array_equal(_np(s.metrics["nonfinite"]), 0)


# ============================================================================
# bad input
# ============================================================================
def test_wrong_action_shape_raises(env_none, state_single):
  s = state_single
  with pytest.raises(ValueError, match=r"\(11,\)"):
    env_none.step(s, jnp.zeros(11))
  with pytest.raises(ValueError, match=r"\(4, 12\)"):
    env_none.step(s, jnp.zeros((4, 12)))


def test_wrong_action_shape_raises_under_vmap(env_none, jit_reset, nbatch):
  s = jit_reset(_keys(0, nbatch))
  with pytest.raises(ValueError, match=r"\(11,\)"):
    jax.vmap(env_none.step)(s, jnp.zeros((nbatch, 11)))


@pytest.mark.parametrize("kwargs,bad", [
    (dict(control_mode="velocity"), "velocity"),
    (dict(reward="dense"), "dense"),
    (dict(episode_steps=0), "0"),
    (dict(control_dt=-0.01), "-0.01"),
    (dict(torque_limit=0.0), "0.0"),
    (dict(reward_weights=(1.0, 2.0)), "(1.0, 2.0)"),
])
def test_bad_env_config_raises(kwargs, bad):
  with pytest.raises(ValueError) as ei:
    EnvConfig(**kwargs)
  assert bad in str(ei.value)


def test_control_dt_must_be_multiple_of_timestep():
  with pytest.raises(ValueError, match="0.0123"):
    QuadrupedEnv(EnvConfig(fault="none", control_dt=0.0123))


@pytest.mark.parametrize("spec,bad", [("XX_knee:free", "XX_knee"), ("FR_knee:broken", "broken"),
                                      ("FR_knee:free@-1", "-1"), ("FR_knee", "FR_knee"),
                                      ("FR_knee:free@", "FR_knee:free@")])
def test_env_with_bad_fault_spec_raises(spec, bad):
  with pytest.raises(ValueError) as ei:
    QuadrupedEnv(EnvConfig(fault=spec))
  assert bad in str(ei.value)
