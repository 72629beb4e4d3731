"""QuadrupedEnv: the MJX quadruped with per-robot joint faults (brax Env interface).

`reset(rng, fault=None)` and `step(state, action)` act on ONE robot; callers
vmap them (or wrap with `brax.envs.wrappers.training`). One control step
(25 ms) = `substeps` physics steps in a `lax.scan`; the PD law, the torque
clip and the fault masks are applied at every physics substep.

Observation (`obs_layout` gives name, size, scale and MuJoCo source of each term; this is the
privileged kind; EnvConfig.obs 'onboard' is what a robot measures itself, mjx_quad/sim/observation.py):
  height        qpos[2]                         torso z (m)
  lateral       qpos[1]                         y offset from the straight path (m)
  quat          qpos[3:7]                       torso orientation (w, x, y, z), world frame
  lin_vel       qvel[0:3]                       torso linear velocity, world frame (m/s)
  ang_vel       qvel[3:6]                       torso angular velocity, body frame (rad/s)
  joint_pos     qpos[jnt_qposadr] - home        12 joint angles relative to the standing pose
  joint_vel     qvel[jnt_dofadr] * 0.1          12 joint velocities (scaled)
  prev_action   the previous action             12, in [-1, 1]
  fault_free    fault flags active now          12, only with EnvConfig.observe_fault
  fault_locked  fault flags active now          12, only with EnvConfig.observe_fault
  history       the base terms above (height .. prev_action, 48 numbers) of the previous H
                control steps, newest first, zeros before the episode's first step
                (H = EnvConfig.history; absent when 0): with observe_fault off, the policy
                infers a fault from its own recent sensing and commands

Domain randomization (EnvConfig.dr, mjx_quad/sim/randomize.py): each robot's draw is made at
reset and kept in info['dr']; its model, motor, action latency, sensor noise and pushes act in
`step`. With the default DRConfig() none of that code is traced.
"""
from __future__ import annotations

from typing import List, Optional, Tuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_quad.sim.quiet_import import mjx as _quiet_mjx

mjx = _quiet_mjx()  # before brax, which imports it too
from brax.envs import base as brax_base  # noqa: E402

from mjx_quad.sim import commands, faults, mjx_impl, observation, randomize, rewards, robot, world  # noqa: E402
from mjx_quad.sim.mjx_impl import check_impl  # noqa: E402,F401  (re-exported)
from mjx_quad.sim.rewards import quat_to_rpy  # noqa: E402  (also importable from here)
from mjx_quad.config import EnvConfig

State = brax_base.State


class QuadrupedEnv(brax_base.Env):
  """A 12-joint quadruped on MJX; one robot per call, vmapped by callers."""

  def __init__(self, config: EnvConfig = EnvConfig()):
    # our packaged MJCF as is (robot None), else the world built from the robot spec; the spec's
    # gains / nominal height fill the config fields left at their defaults (world.effective_config)
    self.mj_model, self.robot, self.world = world.load(config)
    config = world.effective_config(config, self.world)
    self.config = config
    self.fault_spec = faults.parse_spec(config.fault)
    ratio = config.control_dt / self.robot.physics_dt
    self.substeps = int(round(ratio))
    if self.substeps < 1 or abs(ratio - self.substeps) > 1e-6:
      raise ValueError(
          f"control_dt {config.control_dt!r} must be a whole multiple of the model timestep "
          f"{self.robot.physics_dt!r}")
    impl = check_impl(config.impl)
    self.mjx_model, sizes = mjx_impl.model_and_sizes(self.mj_model, impl, config.warp_worlds)
    d = mujoco.MjData(self.mj_model)
    mujoco.mj_resetDataKeyframe(self.mj_model, d, self.robot.home_key_id)
    mujoco.mj_forward(self.mj_model, d)
    self._data0 = mjx.put_data(self.mj_model, d, impl=impl, **sizes)
    r = self.robot
    self._qadr = r.qpos_adr
    self._dadr = r.dof_adr
    self._act = r.actuator_id
    self._eq = r.lock_eq_id
    self._home_qpos = jnp.asarray(r.home_qpos, jnp.float32)
    if ((config.observe_heading or config.observe_odometry)
        and abs(float(observation.yaw(np.asarray(r.home_qpos[3:7], np.float64)))) > 1e-6):
      raise ValueError("EnvConfig.observe_heading / observe_odometry need a home pose at yaw 0 (the start's "
                       f"frame is the world's), got quaternion {list(r.home_qpos[3:7])}")
    self._home = jnp.asarray(r.home_joints, jnp.float32)
    self._qpos0 = jnp.asarray(self.mj_model.qpos0[self._qadr], jnp.float32)
    self._eq_data0 = jnp.asarray(self.mj_model.eq_data, jnp.float32)
    self._action_range = float(np.deg2rad(config.action_range_deg))
    self._max_tilt = float(np.deg2rad(config.max_tilt_deg))
    # data.time is a float32 sum of timesteps and drifts from the nominal k*dt (-6e-8 s at
    # 0.2 s, ~2e-4 s after 10 s): without a tolerance an onset on the substep grid (0.2 s)
    # fires one substep late and the obs at t = 0.2 s reports it inactive.
    self._fault_t_tol = 0.1 * self.robot.physics_dt
    self._base = observation.base_size(config)  # what the history stacks
    self._dr = config.dr if config.dr.enabled else None
    self._lags = randomize.action_lags(config.dr, self.robot.physics_dt, self.substeps) if self._dr else 0
    self._torso = int(r.torso_id)
    self._limit = jnp.asarray(config.torque_limits or (config.torque_limit,) * robot.NUM_JOINTS, jnp.float32)

  # ----- brax Env interface -------------------------------------------------
  @property
  def observation_size(self) -> int:
    return sum(size for _, size, *_ in self.obs_layout())

  @property
  def action_size(self) -> int:
    return robot.NUM_JOINTS

  @property
  def backend(self) -> str:
    return "mjx"

  @property
  def dt(self) -> float:
    return self.config.control_dt

  def obs_layout(self) -> List[Tuple[str, int, float, str]]:
    """(name, size, scale, MuJoCo source) of each observation term, in order."""
    return observation.layout(self.config)

  def actor_obs_layout(self) -> List[Tuple[str, int, float, str]]:
    """The terms the actor and the exported policy see (all but an asymmetric critic's)."""
    return observation.actor_layout(self.config)

  @property
  def actor_observation_size(self) -> int:
    return sum(size for _, size, *_ in self.actor_obs_layout())

  # ----- reset / step -------------------------------------------------------
  def reset(self, rng: jax.Array, fault: Optional[faults.FaultState] = None,
            weights: Optional[jax.Array] = None, onset_scale: Optional[jax.Array] = None) -> State:
    """A fresh robot; its fault is `fault` or drawn from the env's spec (`faults.sample`, with
    the condition weights and onset scale of balanced sampling / the curriculum, if given)."""
    k_fault, k_q, k_next = jax.random.split(rng, 3)
    if fault is None:
      fault = faults.sample(self.fault_spec, self.config.fault_sampler, k_fault, weights, onset_scale)
    noise = self.config.init_noise * jax.random.uniform(
        k_q, (robot.NUM_JOINTS,), minval=-1.0, maxval=1.0)
    qpos = self._home_qpos.at[self._qadr].add(noise)
    data = self._data0.replace(
        qpos=qpos, qvel=jnp.zeros_like(self._data0.qvel), time=jnp.zeros(()),
        ctrl=jnp.zeros_like(self._data0.ctrl), qacc_warmstart=jnp.zeros_like(self._data0.qacc_warmstart),
        eq_active=jnp.zeros_like(self._data0.eq_active))
    prev_action = jnp.zeros(robot.NUM_JOINTS)
    info = {
        "fault": fault,
        "prev_action": prev_action,
        "lock_q": jnp.zeros(robot.NUM_JOINTS),
        "rng": k_next,
        "truncation": jnp.zeros(()),
    }
    if self.config.history:
      info["history"] = jnp.zeros((self.config.history, self._base), jnp.float32)
    key = None
    if self._dr:  # the draw's key comes from k_q's stream, so the other draws stay as without DR
      k_dr, key, info["dr_rng"] = jax.random.split(jax.random.fold_in(k_q, 0xd0), 3)
      info["dr"] = randomize.sample(self._dr, k_dr, robot.NUM_JOINTS, self.robot.physics_dt)
      if self._lags:
        info["past_actions"] = jnp.zeros((self._lags, robot.NUM_JOINTS))
    odo = None
    if self.config.observe_odometry:  # the odometer starts at 0 (the first step adds nothing)
      odo = info["odo"] = jnp.zeros(2)
    if self.config.commands is not None:  # from k_q's stream too: the other draws stay as without
      info["cmd_rng"], k_cmd = jax.random.split(jax.random.fold_in(k_q, 0xc0))
      info["command"], info["command_t"] = commands.at_reset(self.config.commands, k_cmd)
    obs = self._obs(data, self._measure(data, key), prev_action, fault, info.get("history"),
                    info.get("dr"), odo, info.get("command"))
    _, terms = rewards.compute(self._reward_inputs(data, prev_action, info.get("command")), self.config)
    metrics = {k: jnp.zeros(()) for k in terms}
    metrics.update(nonfinite=jnp.zeros(()), fell=jnp.zeros(()))
    return State(pipeline_state=data, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                 metrics=metrics, info=info)

  def step(self, state: State, action: jax.Array) -> State:
    if action.shape != (robot.NUM_JOINTS,):
      raise ValueError(
          f"action must have shape ({robot.NUM_JOINTS},) for one robot (vmap for batches), "
          f"got {tuple(action.shape)}")
    cfg = self.config
    action = jnp.clip(jnp.nan_to_num(action), -1.0, 1.0)
    fault = state.info["fault"]
    data, model, dr, key, info_dr = state.pipeline_state, self.mjx_model, None, None, {}
    if self._dr:
      dr = state.info["dr"]
      rng, k_push, key = jax.random.split(state.info["dr_rng"], 3)
      qvel, push_t = randomize.push(self._dr, k_push, data.qvel, dr["push_t"], data.time)
      data = data.replace(qvel=qvel)
      model = randomize.model(model, dr, self._torso, self._dadr)
      info_dr = {"dr_rng": rng, "dr": dict(dr, push_t=push_t)}
      if self._lags:
        info_dr["past_actions"] = jnp.concatenate([action[None], state.info["past_actions"][:-1]])
    data, lock_q = self._physics(model, data, state.info["lock_q"], action, fault, dr,
                                 state.info.get("past_actions"))
    finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
    rin = self._reward_inputs(data, action, state.info.get("command"))  # the command it acted on
    reward, terms = rewards.compute(rin, cfg)
    rpy = quat_to_rpy(data.qpos[3:7])
    fell = ((data.qpos[2] < cfg.min_height) | (jnp.abs(rpy[0]) > self._max_tilt)
            | (jnp.abs(rpy[1]) > self._max_tilt))
    terminated = fell | ~finite
    steps = jnp.round(data.time / cfg.control_dt)
    truncated = (steps >= cfg.episode_steps) & ~terminated
    reward = jnp.where(finite, reward + cfg.fall_penalty * fell, 0.0)
    history = None
    if cfg.history:  # this step's observation becomes the newest history entry
      history = jnp.concatenate([state.obs[None, :self._base], state.info["history"][:-1]])
    m = self._measure(data, key)
    odo = None
    if cfg.observe_odometry:  # dead reckoning on the estimator's (noisy) velocity
      odo = jnp.where(finite, observation.odometry_step(state.info["odo"], data.qpos[3:7], m["lin_vel"],
                                                        cfg.control_dt, jnp), 0.0)
    cmd = info_cmd = None
    if cfg.commands is not None:  # the command of the next step (a fresh draw once its time came)
      k_next, k_cmd = jax.random.split(state.info["cmd_rng"])
      cmd, due = commands.step(cfg.commands, k_cmd, state.info["command"], state.info["command_t"], data.time)
      info_cmd = {"cmd_rng": k_next, "command": cmd, "command_t": due}
    obs = jnp.where(finite, self._obs(data, m, action, fault, history, dr, odo, cmd), 0.0)
    # keep keys that wrappers (e.g. brax's evaluator) put into the metrics, so the pytree is stable
    metrics = dict(state.metrics, **{k: jnp.where(finite, v, 0.0) for k, v in terms.items()})
    metrics.update(nonfinite=(~finite).astype(jnp.float32), fell=(fell & finite).astype(jnp.float32))
    info = dict(state.info, prev_action=action, lock_q=lock_q,
                truncation=truncated.astype(jnp.float32), **info_dr)
    if cfg.history:
      info["history"] = history
    if odo is not None:
      info["odo"] = odo
    if info_cmd is not None:
      info.update(info_cmd)
    return state.replace(pipeline_state=data, obs=obs, reward=reward,
                         done=(terminated | truncated).astype(jnp.float32),
                         metrics=metrics, info=info)

  # ----- pieces -------------------------------------------------------------
  def torque(self, data: mjx.Data, action: jax.Array, fault: faults.FaultState,
             dr: Optional[randomize.Params] = None) -> jax.Array:
    """Motor torque on the 12 joints: PD (or direct), clipped, fault-masked; under a DR draw
    the gains carry their error and the motor its strength (randomize, DRConfig)."""
    cfg = self.config
    q = data.qpos[self._qadr]
    dq = data.qvel[self._dadr]
    kp, kd = (cfg.kp, cfg.kd) if dr is None else (cfg.kp * dr["kp_scale"], cfg.kd * dr["kd_scale"])
    if cfg.control_mode == "pd":
      target = self._home + action * self._action_range
      tau = kp * (target - q) - kd * dq
    else:
      tau = action * self._limit
    limit = self._limit
    if cfg.torque_speed is not None:
      knee, top = cfg.torque_speed
      limit = limit * jnp.clip((top - jnp.abs(dq)) / (top - knee), 0.0, 1.0)
    tau = jnp.clip(tau, -limit, limit)
    if dr is not None:
      tau = tau * dr["motor_strength"]
    return faults.mask_torque(tau, fault, data.time + self._fault_t_tol)

  def _physics(self, model: mjx.Model, data: mjx.Data, lock_q: jax.Array, action: jax.Array,
               fault: faults.FaultState, dr: Optional[randomize.Params] = None,
               past_actions: Optional[jax.Array] = None) -> Tuple[mjx.Data, jax.Array]:
    """`substeps` physics steps under a fixed action (lax.scan), or under the action that the
    draw's latency lets act at each substep."""

    def substep(carry, i):
      data, lock_q = carry
      a = action if past_actions is None else randomize.delayed_action(
          action, past_actions, dr["latency"], i, self.substeps)
      _, locked_now = faults.active(fault, data.time + self._fault_t_tol)
      q = data.qpos[self._qadr]
      newly = locked_now & ~data.eq_active[self._eq]
      lock_q = jnp.where(newly, jnp.where(jnp.isnan(fault.lock_angle), q, fault.lock_angle), lock_q)
      eq_active = data.eq_active.at[self._eq].set(locked_now)
      eq_data = self._eq_data0.at[self._eq, 0].set(lock_q - self._qpos0)
      ctrl = jnp.zeros_like(data.ctrl).at[self._act].set(self.torque(data, a, fault, dr))
      data = mjx.step(model.replace(eq_data=eq_data), data.replace(ctrl=ctrl, eq_active=eq_active))
      return (data, lock_q), None

    (data, lock_q), _ = jax.lax.scan(substep, (data, lock_q), jnp.arange(self.substeps))
    return data, lock_q

  def _measure(self, data: mjx.Data, noise_key: Optional[jax.Array] = None) -> dict:
    """What the robot's sensors read now (observation.measure), with the draw's noise if a key."""
    m = observation.measure(self.config, data.qpos, data.qvel, self._qadr, self._dadr, self._home, jnp)
    return m if noise_key is None else randomize.add_noise(self._dr, noise_key, m)

  def _obs(self, data: mjx.Data, m: dict, prev_action: jax.Array, fault: faults.FaultState,
           history: Optional[jax.Array] = None, dr: Optional[randomize.Params] = None,
           odo: Optional[jax.Array] = None, cmd: Optional[jax.Array] = None) -> jax.Array:
    parts = observation.base_terms(self.config, m, prev_action)
    flags = [f.astype(jnp.float32) for f in faults.active(fault, data.time + self._fault_t_tol)]
    path = data.qpos[0:1] - self.config.target_speed * data.time
    if self.config.observe_fault:
      parts += flags
    if self.config.observe_path:
      parts.append(path)
    if odo is not None:
      parts.append(observation.odometry_term(odo, self.config.target_speed, data.time, jnp))
    if cmd is not None:
      parts.append(cmd)
    if history is not None:
      parts.append(history.reshape(-1))
    if self.config.critic_obs == "privileged":  # the critic's term (observation.CRITIC_SOURCE)
      parts += observation.privileged_state(data.qpos, data.qvel, self._qadr, self._dadr, self._home,
                                            jnp) + flags + [path]
      if dr is not None:
        parts += [dr["friction"][None], dr["mass_scale"][None], dr["torso_mass_add"][None],
                  dr["com_offset"], dr["motor_strength"], dr["latency"][None].astype(jnp.float32) / 10.0]
    return jnp.concatenate(parts).astype(jnp.float32)

  def _reward_inputs(self, data: mjx.Data, prev_action: jax.Array,
                     cmd: Optional[jax.Array] = None) -> rewards.RewardInputs:
    return rewards.inputs(data.qpos, data.qvel, data.time, prev_action, cmd)
