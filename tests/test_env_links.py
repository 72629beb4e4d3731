"""Env behaviour at its boundaries: fault timing per physics substep (off-grid and late onsets),
fall thresholds at +-2 % of the boundary, a fall on the last step of an episode, auto-reset's
fault redraw, and the observation without fault flags.

Expectations come from the definitions (substep grid, README thresholds), computed here:
  * a fault acts from the first physics substep whose (nominal) time is >= its onset. So an
    onset between two substeps (0.2075 s, between 0.205 and 0.210) must behave EXACTLY like an
    onset at the next substep (0.210 s), and differently from one substep earlier and from the
    next control step. The same at 9 s, where the float32 simulator clock (a running sum of
    5 ms timesteps, computed here with numpy) has drifted 1.6e-4 s ahead of the nominal time.
  * the fall test uses torque control with zero action, the legs folded and no foot contact: the
    whole robot is in free fall, its orientation does not change, and an upward start velocity
    of 3 g h makes the semi-implicit Euler height after 5 substeps equal the start height
    (z5 = z0 + 5 h v0 - 15 g h^2), so the robot is judged at the height and tilt placed.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs import base as brax_base

from mjx_quad.sim import faults
from mjx_quad.config import EnvConfig, FaultConfig
from mjx_quad.sim.auto_reset import AutoReset
from mjx_quad.sim.env import QuadrupedEnv

H = 0.005        # physics timestep of the MJCF
DT = 0.025       # control period
FR_KNEE = 2
G = 9.81
UPSIDE_DOWN = np.array([0.0, 1.0, 0.0, 0.0])
FOLDED = np.array([0.0, 1.9, -0.8] * 4)  # hips swung back, knees straight-ish: feet up near the torso


def _np(x):
  return np.asarray(jax.device_get(x), np.float64)


def clock(k):
  """The simulator's float32 time after k substeps (a running float32 sum, as mjx.step adds)."""
  t, h = np.float32(0.0), np.float32(H)
  for _ in range(k):
    t = np.float32(t + h)
  return t


def _with(state, **fields):
  return state.replace(pipeline_state=state.pipeline_state.replace(**fields))


# ============================================================================ per-substep timing
@pytest.mark.parametrize("k1", [40, 1800], ids=["onset_0.2s", "onset_9s"])
@pytest.mark.parametrize("kind", ["free", "locked"])
def test_fault_acts_from_the_first_substep_at_or_after_onset(k1, kind, env_none, jit_reset, jit_step,
                                                             stack_faults, nbatch):
  """Robots A..D start identical (same key, same actions) one control step before substep k1.
  Onsets: A between substeps k1+1 and k1+2, B at k1+2, C at k1+1, D at k1+5 (next control step)."""
  assert nbatch == 4
  k0 = k1 - 5
  assert abs(float(clock(k1)) - k1 * H) < 2e-4  # the drift the tolerance must cover
  onsets = [(k1 + 1.5) * H, (k1 + 2) * H, (k1 + 1) * H, (k1 + 5) * H]
  specs = [f"FR_knee:{kind}@{t:.4f}" for t in onsets]
  keys = jnp.stack([jax.random.PRNGKey(7)] * nbatch)
  s = jit_reset(keys, stack_faults(specs))
  s = _with(s, time=jnp.full((nbatch,), clock(k0), jnp.float32))
  a = np.zeros((nbatch, 12), np.float32)
  a[:, FR_KNEE] = 1.0  # drive the knee hard: its motor torque saturates at 25 N*m
  a = jnp.asarray(a)
  dof, qa = int(env_none.robot.dof_adr[FR_KNEE]), int(env_none.robot.qpos_adr[FR_KNEE])

  s1 = jit_step(s, a)  # substeps k0 .. k0+4: no fault yet
  f1 = _np(s1.pipeline_state.qfrc_actuator)[:, dof]
  assert np.all(np.abs(f1) > 1.0), f1
  np.testing.assert_array_equal(_np(s1.obs)[:, 48:72], 0.0)  # no flag before any onset

  s2 = jit_step(s1, a)  # substeps k1 .. k1+4
  f2 = _np(s2.pipeline_state.qfrc_actuator)[:, dof]
  np.testing.assert_array_equal(f2[:3], 0.0)  # A, B, C: motor off by the last substep
  assert abs(f2[3]) > 1.0  # D: motor on for the whole step
  q2, v2 = _np(s2.pipeline_state.qpos), _np(s2.pipeline_state.qvel)
  # A == B exactly (same first faulty substep); A != C (one substep earlier); A != D
  np.testing.assert_array_equal(q2[0], q2[1])
  np.testing.assert_array_equal(v2[0], v2[1])
  # a free knee differs in velocity (one substep of 25 N*m less); a locked one in its held angle
  x = v2[:, dof] if kind == "free" else q2[:, qa]
  tol = 1e-2 if kind == "free" else 1e-3
  assert abs(x[0] - x[2]) > tol and abs(x[0] - x[3]) > tol, x
  if kind == "locked":  # braked from k1+2 / k1+1 (2-3 time constants of the brake): nearly at rest
    assert np.all(np.abs(v2[:3, dof]) < 0.1 * abs(v2[3, dof])), v2[:, dof]
  # flags at the end of the step (t = (k1+5) h): on for all four (D's onset is this instant)
  off = 48 if kind == "free" else 60
  np.testing.assert_array_equal(_np(s2.obs)[:, off + FR_KNEE], 1.0)

  # the lock holds the captured angle while the knee is driven hard; a free knee is not held
  qs = [q2[:, qa]]
  st = s2
  for _ in range(6):
    st = jit_step(st, a)
    qs.append(_np(st.pipeline_state.qpos)[:, qa])
  qs = np.array(qs)
  np.testing.assert_array_equal(_np(st.pipeline_state.qpos)[0], _np(st.pipeline_state.qpos)[1])
  dev = np.abs(qs - qs[0]).max(axis=0)
  if kind == "locked":
    assert np.all(dev[:3] < np.deg2rad(1.0)), np.rad2deg(dev)  # the fault definition's bound
  else:
    assert np.all(dev[:3] > np.deg2rad(1.0)), np.rad2deg(dev)


# ============================================================================ fall thresholds
def _quat(roll=0.0, pitch=0.0, yaw=0.0):
  """ZYX (yaw, pitch, roll) -> (w, x, y, z)."""
  cr, sr = np.cos(roll / 2), np.sin(roll / 2)
  cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
  cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
  return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                   cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def _rpy(q):
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  return (np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
          np.arcsin(np.clip(2 * (w * y - z * x), -1, 1)))


LO, HI = 0.98, 1.02
CASES = [  # (height, roll deg, pitch deg, yaw deg, fell)
    [(0.15 * LO, 0, 0, 0, 1), (0.15 * HI, 0, 0, 0, 0), (0.8, 60 * LO, 0, 0, 0), (0.8, 60 * HI, 0, 0, 1)],
    [(0.8, -60 * HI, 0, 0, 1), (0.8, -60 * LO, 0, 0, 0), (0.8, 0, 60 * HI, 0, 1), (0.8, 0, 60 * LO, 0, 0)],
    [(0.8, 0, -60 * HI, 0, 1), (0.8, 0, -60 * LO, 0, 0), (0.8, 60 * LO, 0, 90, 0), (0.8, 0, 60 * HI, 90, 1)],
]


@pytest.mark.slow  # shares the torque-mode compile with test_env.py's torque test
@pytest.mark.parametrize("case", range(len(CASES)))
def test_fall_thresholds_at_two_percent_of_the_boundary(case, jit_reset_tm, jit_step_tm, nbatch):
  rows = CASES[case]
  s = jit_reset_tm(jax.random.split(jax.random.PRNGKey(case), nbatch))
  qpos, qvel = _np(s.pipeline_state.qpos), np.zeros(_np(s.pipeline_state.qvel).shape)
  for b, (z, r, p, y, _) in enumerate(rows):
    qpos[b, 2] = z
    qpos[b, 3:7] = _quat(*np.deg2rad([r, p, y]))
    qpos[b, 7:] = FOLDED
    qvel[b, 2] = 3 * G * H
  s = _with(s, qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.asarray(qvel, jnp.float32))
  s = jit_step_tm(s, jnp.zeros((nbatch, 12)))
  q = _np(s.pipeline_state.qpos)
  # the setup holds: same height (+-0.3 mm) and tilt (+-0.05 deg) as placed, no contact
  np.testing.assert_allclose(q[:, 2], [r[0] for r in rows], atol=3e-4)
  roll, pitch = _rpy(q[:, 3:7])
  np.testing.assert_allclose(np.rad2deg(roll), [r[1] for r in rows], atol=0.05)
  np.testing.assert_allclose(np.rad2deg(pitch), [r[2] for r in rows], atol=0.05)
  want = [r[4] for r in rows]
  np.testing.assert_array_equal(_np(s.done), want)
  np.testing.assert_array_equal(_np(s.metrics["fell"]), want)
  np.testing.assert_array_equal(_np(s.info["truncation"]), 0)


# ============================================================================ the last step
def test_a_fall_on_the_last_step_terminates(env_none, jit_reset, jit_step, nbatch):
  """400-step episodes: robots placed one step (or two) before the limit, on the drifted clock."""
  E = env_none.config.episode_steps
  s = jit_reset(jax.random.split(jax.random.PRNGKey(3), nbatch))
  qpos, qvel = _np(s.pipeline_state.qpos), _np(s.pipeline_state.qvel)
  qpos[0, 3:7] = UPSIDE_DOWN             # 0: falls on the last step
  qvel[3] = np.nan                       # 3: physics blows up on the last step
  t = np.array([clock(5 * (E - 1))] * 3 + [clock(5 * (E - 1))], np.float32)
  t[2] = clock(5 * (E - 2))              # 2: upright, two steps before the limit
  s = _with(s, qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.asarray(qvel, jnp.float32), time=jnp.asarray(t))
  s = jit_step(s, jnp.zeros((nbatch, 12)))
  np.testing.assert_array_equal(_np(s.done), [1, 1, 0, 1])
  np.testing.assert_array_equal(_np(s.info["truncation"]), [0, 1, 0, 0])  # 1: upright at the limit
  np.testing.assert_array_equal(_np(s.metrics["fell"]), [1, 0, 0, 0])
  np.testing.assert_array_equal(_np(s.metrics["nonfinite"]), [0, 0, 0, 1])


# ============================================================================ auto-reset faults
class _EndsOnCommand(brax_base.Env):
  """A physics-free env around a real QuadrupedEnv's reset: step ends robots whose action[0] > 0."""

  def __init__(self, env):
    self._env = env

  def reset(self, rng, fault=None, weights=None, onset_scale=None):
    return self._env.reset(rng, fault, weights, onset_scale)

  @property
  def config(self):
    return self._env.config

  def step(self, state, action):
    info = dict(state.info, truncation=jnp.zeros(()), prev_action=action)
    return state.replace(done=(action[0] > 0).astype(jnp.float32), reward=jnp.ones(()), info=info)

  @property
  def observation_size(self):
    return self._env.observation_size

  @property
  def action_size(self):
    return 12

  @property
  def backend(self):
    return "none"


@pytest.fixture(scope="module")
def onset_env():
  """'random' faults (always one), onsets uniform in [0, 5] s: a redraw changes the onset w.p. 1."""
  return QuadrupedEnv(EnvConfig(fault="random", fault_sampler=FaultConfig(healthy_prob=0.0,
                                                                          onset_range_s=(0.0, 5.0))))


@pytest.mark.parametrize("keep_fault", [False, True])
def test_auto_reset_redraws_the_fault_unless_kept(onset_env, keep_fault):
  n = 64
  env = AutoReset(_EndsOnCommand(onset_env), keep_fault=keep_fault)
  s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
  a = np.zeros((n, 12), np.float32)
  a[::2, 0] = 1.0  # even robots end their episode
  s = _with(s, time=jnp.full((n,), 1.0, jnp.float32))
  nxt = jax.jit(jax.vmap(env.step))(s, jnp.asarray(a))
  done = _np(nxt.done) > 0
  np.testing.assert_array_equal(done, np.arange(n) % 2 == 0)
  old, new = s.info["fault"], nxt.info["fault"]
  same = np.array([all(np.array_equal(np.asarray(getattr(old, f))[b], np.asarray(getattr(new, f))[b],
                                      equal_nan=True) for f in ("free", "locked", "onset_s", "lock_angle"))
                   for b in range(n)])
  assert same[~done].all()  # running robots keep theirs
  if keep_fault:
    assert same[done].all()
  else:
    assert not same[done].any()  # every finished robot drew a new fault (a new continuous onset)
    failed = np.asarray(new.free | new.locked)[done]
    assert len({tuple(r) for r in failed.astype(int)}) > 4  # from the spec, not one fixed fault
  np.testing.assert_array_equal(_np(nxt.pipeline_state.time), np.where(done, 0.0, 1.0))


def test_auto_reset_mix_draws_fresh_faults_with_the_robots_weights(onset_env):
  """AutoReset(mix=True): weights and onset scale ride along every robot and steer its redraws."""
  n = 64
  env = AutoReset(_EndsOnCommand(onset_env), mix=True)
  s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), n))
  np.testing.assert_allclose(_np(s.info["fault_weights"]),  # the sampler's own law: no healthy robots
                             np.tile([0.0] + [1.0 / 24] * 24, (n, 1)), rtol=1e-6)
  np.testing.assert_array_equal(_np(s.info["onset_scale"]), np.ones(n))
  rl_hip_locked = faults.condition_names().index("RL_hip:locked")
  w = np.zeros((n, faults.NUM_CONDITIONS), np.float32)
  w[:, rl_hip_locked] = 1.0
  s = _with(s, time=jnp.full((n,), 1.0, jnp.float32))
  s = s.replace(info=dict(s.info, fault_weights=jnp.asarray(w), onset_scale=jnp.full((n,), 0.2)))
  a = np.zeros((n, 12), np.float32)
  a[::2, 0] = 1.0  # even robots end their episode
  nxt = jax.jit(jax.vmap(env.step))(s, jnp.asarray(a))
  done = _np(nxt.done) > 0
  new = nxt.info["fault"]
  j = faults.robot.joint_index("RL_hip")
  locked, free = np.asarray(new.locked), np.asarray(new.free)
  assert locked[done, j].all() and not free[done].any() and locked[done].sum() == done.sum()
  onset = np.asarray(new.onset_s)[done, j]
  assert onset.min() >= 0.0 and onset.max() <= 1.0 + 1e-6 and onset.std() > 0.1  # [0, 0.2 x 5 s]
  old_failed = np.asarray(s.info["fault"].locked | s.info["fault"].free)[~done]
  np.testing.assert_array_equal(np.asarray(new.locked | new.free)[~done], old_failed)
  np.testing.assert_array_equal(_np(nxt.info["fault_weights"]), w)  # carried by all robots
  np.testing.assert_allclose(_np(nxt.info["onset_scale"]), 0.2)


# ============================================================================ observe_fault=False
def test_observation_without_fault_flags(env_none):
  env = QuadrupedEnv(EnvConfig(fault="FR_knee:free", observe_fault=False))
  assert env.observation_size == 48
  names = [n for n, *_ in env.obs_layout()]
  assert "fault_free" not in names and "fault_locked" not in names
  key = jax.random.PRNGKey(5)
  o = np.asarray(env.reset(key).obs)
  assert o.shape == (48,)
  full = np.asarray(env_none.reset(key).obs)
  np.testing.assert_array_equal(o, full[:48])  # the same terms, flags left out
  # the same fault with flags on: they are in the 72-number observation and not in the 48
  with_flags = QuadrupedEnv(EnvConfig(fault="FR_knee:free"))
  f = np.asarray(with_flags.reset(key).obs)
  assert f.shape == (72,) and f[48 + FR_KNEE] == 1.0


# ============================================================================ one place per number
def test_lock_brake_lives_in_the_mjcf_only(env_none):
  import dataclasses

  from mjx_quad.config_json import env_config_from_dict
  names = {f.name for f in dataclasses.fields(EnvConfig)}
  assert not names & {"lock_kp", "lock_kd"}  # no config knob that nothing reads
  # files written before (shipped policy.json, old config.json) still load; the old keys had no effect
  d = dataclasses.asdict(EnvConfig())
  assert env_config_from_dict(dict(d, lock_kp=2000.0, lock_kd=20.0)) == EnvConfig()
  with pytest.raises(ValueError, match="lock_kq"):
    env_config_from_dict(dict(d, lock_kq=1.0))
  # the brake: the 12 lock equalities' solref (time constant 0.01 s, damping ratio 1)
  m = env_none.mj_model
  eq = np.asarray(env_none.robot.lock_eq_id)
  assert len(eq) == 12
  np.testing.assert_allclose(m.eq_solref[eq], np.tile([0.01, 1.0], (12, 1)))
