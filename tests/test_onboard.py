"""The onboard observation and domain randomization, against hand-derived numbers and MuJoCo's
own quaternion functions (mjx_quad/sim/observation.py, mjx_quad/sim/randomize.py)."""
import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_quad.config import DR_PRESETS, OBS_NOISE_SCALE, DRConfig, EnvConfig
from mjx_quad.sim import observation, randomize


def _quat_np(rng):
  q = rng.normal(size=4)
  return q / np.linalg.norm(q)


def test_rotate_to_body_matches_mujoco():
  rng = np.random.default_rng(0)
  for _ in range(20):
    q, v = _quat_np(rng), rng.normal(size=3)
    qinv, want = np.zeros(4), np.zeros(3)
    mujoco.mju_negQuat(qinv, q)
    mujoco.mju_rotVecQuat(want, v, qinv)  # R(q)^T v
    np.testing.assert_allclose(observation.rotate_to_body(q, v), want, atol=1e-12)
    np.testing.assert_allclose(np.asarray(observation.rotate_to_body(jnp.asarray(q), jnp.asarray(v), jnp)),
                               want, atol=1e-6)


@pytest.mark.parametrize("theta", [0.0, 0.3, -0.7])
def test_gravity_of_a_pitched_torso(theta):
  # pitch theta about y: R = R_y(theta), R^T (0, 0, -1) = (sin theta, 0, -cos theta)
  q = np.array([np.cos(theta / 2), 0.0, np.sin(theta / 2), 0.0])
  np.testing.assert_allclose(observation.gravity(q), [np.sin(theta), 0.0, -np.cos(theta)], atol=1e-12)
  # roll phi about x: R^T (0, 0, -1) = (0, -sin phi, -cos phi)
  q = np.array([np.cos(theta / 2), np.sin(theta / 2), 0.0, 0.0])
  np.testing.assert_allclose(observation.gravity(q), [0.0, -np.sin(theta), -np.cos(theta)], atol=1e-12)


def test_onboard_layout_reads_nothing_privileged():
  cfg = EnvConfig(obs="onboard", history=2, observe_body_vel=True)
  names = [t[0] for t in observation.layout(cfg)]
  assert names == ["gravity", "ang_vel", "joint_pos", "joint_vel", "prev_action", "lin_vel_body",
                   "fault_free", "fault_locked", "history"]
  assert not set(names) & set(observation.PRIVILEGED_TERMS) and "quat" not in names
  base = observation.base_size(cfg)
  assert base == 3 + 3 + 36 + 3
  assert dict((t[0], t[1]) for t in observation.layout(cfg))["history"] == 2 * base
  assert all(observation.SENSORS[n] is not None for n in names if n not in ("prev_action", "history"))


def test_onboard_refuses_privileged_switches():
  with pytest.raises(ValueError, match="observe_path"):
    EnvConfig(obs="onboard", observe_path=True)
  with pytest.raises(ValueError, match="observe_body_vel"):
    EnvConfig(observe_body_vel=True)
  with pytest.raises(ValueError, match="'telepathic'"):
    EnvConfig(obs="telepathic")


@pytest.mark.parametrize("bad, match", [
    (dict(latency_s=(0.05, 0.0)), "latency_s range is inverted"),
    (dict(latency_s=(-0.01, 0.02)), "latency_s must not be negative"),
    (dict(noise_level=-1.0), "noise_level"),
    (dict(friction=(0.5, float("nan"))), "friction must be a finite"),
    (dict(push_interval_s=(0.0, 1.0)), "push_interval_s must be > 0"),
])
def test_dr_config_refuses_bad_ranges(bad, match):
  with pytest.raises(ValueError, match=match):
    DRConfig(**bad)


def test_dr_presets():
  assert not DR_PRESETS["none"].enabled and DR_PRESETS["default"].enabled
  d = DR_PRESETS["default"]
  assert d.latency_s[1] >= 0.05 and d.push_speed[1] >= 1.0 and d.friction[0] <= 0.3
  with pytest.raises(ValueError, match="'wild'"):
    from mjx_quad.config import dr_preset
    dr_preset("wild")


@pytest.mark.parametrize("latency, want", [(0, [0, 0, 0, 0, 0]), (3, [1, 1, 1, 0, 0]),
                                           (5, [1, 1, 1, 1, 1]), (7, [2, 2, 1, 1, 1]),
                                           (10, [2, 2, 2, 2, 2])])
def test_delayed_action_lags(latency, want):
  # 5 substeps of 5 ms; the action of l control steps ago acts at substep i when it is the newest
  # one computed at least `latency` substeps before: (k - l) * 5 <= k * 5 + i - latency
  a = jnp.full(12, 0.0)
  past = jnp.stack([jnp.full(12, 1.0), jnp.full(12, 2.0)])  # 1, 2 control steps ago
  got = [int(randomize.delayed_action(a, past, jnp.int32(latency), jnp.int32(i), 5)[0]) for i in range(5)]
  assert got == want


def test_action_lags_and_latency_rounding():
  cfg = DRConfig(latency_s=(0.0, 0.05))
  assert randomize.latency_substeps(cfg, 0.005) == (0, 10)
  assert randomize.action_lags(cfg, 0.005, 5) == 2
  assert randomize.action_lags(DRConfig(latency_s=(0.0, 0.026)), 0.005, 5) == 1  # 5 substeps: 25 ms
  assert randomize.action_lags(DRConfig(latency_s=(0.0, 0.028)), 0.005, 5) == 2  # 6 substeps


@pytest.fixture(scope="module")
def dr_env():
  from mjx_quad.sim.env import QuadrupedEnv
  return QuadrupedEnv(EnvConfig(obs="onboard", fault="none", dr=DRConfig(
      friction=(0.5, 0.5), mass_scale=(1.2, 1.2), torso_mass_add=(1.0, 1.0), com_offset=0.01,
      motor_strength=(0.5, 0.5), kp_scale=(1.0, 1.0), noise_level=1.0)))


def test_model_fields_under_a_fixed_draw(dr_env):
  p = jax.jit(dr_env.reset)(jax.random.PRNGKey(0)).info["dr"]
  base = dr_env.mjx_model
  m = randomize.model(base, p, dr_env._torso, dr_env._dadr)
  np.testing.assert_allclose(m.geom_friction[:, 0], 0.5 * base.geom_friction[:, 0], rtol=1e-6)
  np.testing.assert_allclose(m.geom_friction[:, 1:], base.geom_friction[:, 1:])
  want = 1.2 * np.asarray(base.body_mass)
  want[dr_env._torso] += 1.0
  np.testing.assert_allclose(m.body_mass, want, rtol=1e-6)
  off = np.asarray(m.body_ipos - base.body_ipos)
  assert np.all(np.abs(off[dr_env._torso]) <= 0.01) and np.abs(off[dr_env._torso]).max() > 0
  assert np.all(off[np.arange(len(off)) != dr_env._torso] == 0)


def test_motor_strength_scales_the_torque(dr_env):
  st = jax.jit(dr_env.reset)(jax.random.PRNGKey(1))
  data, fault = st.pipeline_state, st.info["fault"]
  a = jnp.linspace(-1, 1, 12)
  full = dr_env.torque(data, a, fault)
  half = dr_env.torque(data, a, fault, st.info["dr"])
  np.testing.assert_allclose(half, 0.5 * full, rtol=1e-6, atol=1e-7)


def test_sensor_noise_is_bounded_and_present(dr_env):
  from mjx_quad.sim.env import QuadrupedEnv
  clean = QuadrupedEnv(dataclasses.replace(dr_env.config, dr=DRConfig()))
  key = jax.random.PRNGKey(2)
  noisy, plain = jax.jit(dr_env.reset)(key).obs, jax.jit(clean.reset)(key).obs
  off = 0
  scale = {"gravity": OBS_NOISE_SCALE["gravity"], "ang_vel": OBS_NOISE_SCALE["gyro"],
           "joint_pos": OBS_NOISE_SCALE["joint_pos"], "joint_vel": OBS_NOISE_SCALE["joint_vel"] * 0.1,
           "prev_action": 0.0}
  for name, size, _, _ in dr_env.obs_layout():
    d = np.abs(np.asarray(noisy[off:off + size] - plain[off:off + size]))
    if name in scale:
      assert d.max() <= scale[name] * (1 + 1e-5), name
      assert (d.max() > 0.1 * scale[name]) == (scale[name] > 0), name
    off += size


def test_push_kicks_the_torso_by_its_speed():
  cfg = DRConfig(push_speed=(1.5, 1.5), push_interval_s=(2.0, 2.0))
  qvel = jnp.zeros(18)
  v, t_next = randomize.push(cfg, jax.random.PRNGKey(3), qvel, jnp.float32(1.0), jnp.float32(1.0))
  assert float(jnp.linalg.norm(v[0:2])) == pytest.approx(1.5, rel=1e-6)
  assert float(jnp.abs(v[2:]).max()) == 0.0 and float(t_next) == pytest.approx(3.0)
  v, t_next = randomize.push(cfg, jax.random.PRNGKey(3), qvel, jnp.float32(1.5), jnp.float32(1.0))
  assert float(jnp.abs(v).max()) == 0.0 and float(t_next) == pytest.approx(1.5)  # not yet due


def test_asymmetric_critic_sees_privileged_state_the_actor_does_not(tmp_path):
  from mjx_quad.agent import td3
  from mjx_quad.config import TD3Config
  from mjx_quad.deploy import export
  from mjx_quad.sim.env import QuadrupedEnv
  cfg = EnvConfig(obs="onboard", history=1, fault="FR_knee:free", critic_obs="privileged",
                  dr=DRConfig(friction=(0.7, 0.7), motor_strength=(0.8, 0.8)))
  env = QuadrupedEnv(cfg)
  names = [t[0] for t in env.obs_layout()]
  assert names[-1] == observation.CRITIC_TERM and observation.CRITIC_TERM not in [t[0] for t in env.actor_obs_layout()]
  crit = env.observation_size - env.actor_observation_size
  assert crit == 36 + 24 + 1 + 19 == observation.critic_size(cfg)
  st = jax.jit(env.reset)(jax.random.PRNGKey(4))
  part = np.asarray(st.obs[env.actor_observation_size:])
  q, v = np.asarray(st.pipeline_state.qpos), np.asarray(st.pipeline_state.qvel)
  np.testing.assert_allclose(part[:6], [q[2], q[1], *q[3:7]], atol=1e-6)   # height, lateral, quat
  np.testing.assert_allclose(part[36:48], [0, 0, 1] + [0] * 9)            # FR_knee free from 0 s
  np.testing.assert_allclose(part[61:63], [0.7, 1.0], rtol=1e-6)          # friction, mass scale
  np.testing.assert_allclose(part[67:79], [0.8] * 12, rtol=1e-6)          # motor strength
  # the actor reads the onboard part alone: its first layer is that wide, and so is the export
  nets = td3.make_networks(12, TD3Config(), env.actor_observation_size)
  agent = td3.init(jax.random.PRNGKey(5), env.observation_size, 12, nets, TD3Config())
  assert agent.actor_params["params"]["Dense_0"]["kernel"].shape[0] == env.actor_observation_size
  a_full = nets.actor.apply(agent.actor_params, st.obs)
  a_cut = nets.actor.apply(agent.actor_params, st.obs.at[env.actor_observation_size:].set(99.0))
  np.testing.assert_array_equal(a_full, a_cut)
  from mjx_quad.agent import normalizer
  stats = normalizer.init(env.observation_size)
  export.save_policy(str(tmp_path / "p"), agent.actor_params, env=env, obs_stats=stats)
  pol = export.load_policy(str(tmp_path / "p"))
  assert pol.obs_size == env.actor_observation_size
  np.testing.assert_allclose(pol(np.asarray(st.obs[:env.actor_observation_size])), np.asarray(a_full), atol=1e-5)


def test_heading_is_the_zyx_yaw_by_scipy():
  from scipy.spatial.transform import Rotation
  from mjx_quad.sim import observation
  rng = np.random.default_rng(11)
  for _ in range(20):
    yaw, pitch, roll = rng.uniform(-3.1, 3.1), rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2)
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    q = np.array([w, x, y, z])
    assert float(observation.yaw(q)) == pytest.approx(yaw, abs=1e-9)
    np.testing.assert_allclose(observation.heading(q), [np.cos(yaw), np.sin(yaw)], atol=1e-9)
  with pytest.raises(ValueError, match="observe_heading is an onboard term"):
    EnvConfig(observe_heading=True)
  with pytest.raises(ValueError, match="heading_weight -0.1 acts on the onboard reward.s heading term"):
    EnvConfig(heading_weight=-0.1)
