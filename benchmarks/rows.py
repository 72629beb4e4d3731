"""The MJX throughput rows: ceiling, env, rollout, training (memory and profile: breakdown.py).

Every row returns a flat dict (`row`, `num_envs`, the figures, `compile_s`, timing details);
`benchmarks/run.py` prints and saves them. All rates count ENV CONTROL STEPS (one robot, one
25 ms step = `substeps` physics steps) per second, as DESIGN.md's "Throughput" defines.

Each timed call is one jitted chunk of K = `TrainConfig.env_steps_per_iter` control steps of
all N robots (the training iteration's rollout length), so dispatch overhead is paid as in
training: once per K steps.

  ceiling   raw `mjx.step` of the same model, vmapped, `substeps` per control step in a
            lax.scan, controls fixed at zero (robots start from the home pose and collapse:
            contacts and joint limits stay active), no env logic at all.
  ceiling_hold  the same with the PD law holding the home pose before each physics step
            (standing robots: a walking robot's contact load, not a collapsed one's).
  env       `AutoReset(QuadrupedEnv(fault='random'))`.step: PD + torque clip + fault masks
            every substep, reward terms, observation, termination, auto-reset; uniform
            random actions.
  env_hold  the same env with no fault and zero actions (the PD law holding the home pose):
            ceiling_hold's physics load, so env_hold / ceiling_hold is the env's own overhead
            (PD, fault masks, lock brakes, reward, observation, auto-reset), and env / env_hold
            what random faults and random actions add to the physics itself.
  rollout   `collect_learn.env_step` scanned K times: env + actor (normalised obs) + exploration
            noise + replay insert + running obs statistics (no TD3 update).
  training  `Trainer.iteration`: the rollout above plus G TD3 updates of batch B.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
from typing import Any, Dict, Optional

import jax
import jax.numpy as jnp
from mujoco import mjx

from benchmarks import timing
from mjx_quad.train import iteration as collect_learn
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.sim.auto_reset import AutoReset
from mjx_quad.sim.env import QuadrupedEnv
from mjx_quad.train.trainer import Trainer


@dataclasses.dataclass(frozen=True)
class Options:
  """How hard to measure, and the learner sizes (defaults = the package's TrainConfig)."""
  repeats: int = 5
  min_repeat_s: float = 0.5
  fault: str = "random"
  robot: Optional[str] = None  # robot spec (EnvConfig.robot); None = our robot
  impl: str = "jax"            # MJX implementation (EnvConfig.impl): jax | warp
  warp_worlds: int = 16384     # impl warp: contact buffers for this many robots (the largest batch)
  env_steps_per_iter: int = TrainConfig.env_steps_per_iter   # K
  updates_per_iter: int = TrainConfig.updates_per_iter       # G (default UTD)
  batch_size: int = TrainConfig.batch_size                   # B
  buffer_size: int = TrainConfig.buffer_size
  seed: int = 0

  def train_config(self, num_envs: int, **kw) -> TrainConfig:
    base = dict(num_envs=num_envs, env_steps_per_iter=self.env_steps_per_iter,
                updates_per_iter=self.updates_per_iter, batch_size=self.batch_size,
                buffer_size=self.buffer_size, seed=self.seed)
    base.update(kw)
    return TrainConfig(**base)

  def env_config(self) -> EnvConfig:
    return EnvConfig(fault=self.fault, robot=self.robot, impl=self.impl, warp_worlds=self.warp_worlds)


def _rate_fields(m: timing.Measurement, steps_per_call: int) -> Dict[str, Any]:
  return {"env_steps_per_s": steps_per_call / m.call_s, **m.summary()}


def _reset_batch(env, n: int, seed: int):
  keys = jax.random.split(jax.random.PRNGKey(seed), n)
  reset = jax.jit(jax.vmap(env.reset))
  state = reset(keys)
  jax.block_until_ready(state)
  return state


# ----- 1. ceiling -----------------------------------------------------------------
def ceiling(n: int, opts: Options, hold: bool = False) -> Dict[str, Any]:
  """Raw `mjx.step`, `substeps` per control step, K control steps per call; no env logic.

  hold=False: controls fixed at zero (the robots collapse into many ground contacts).
  hold=True (row `ceiling_hold`): before each physics step the PD law holding the home pose,
  ctrl = clip(kp (home - q) - kd dq): standing robots, a walking robot's contact load.
  """
  base = QuadrupedEnv(opts.env_config())
  cfg, r = base.config, base.robot
  model, substeps, k = base.mjx_model, base.substeps, opts.env_steps_per_iter
  data = _reset_batch(base, n, opts.seed).pipeline_state
  qadr, dadr, act = (jnp.asarray(a) for a in (r.qpos_adr, r.dof_adr, r.actuator_id))
  home = jnp.asarray(r.home_joints, jnp.float32)

  def physics_step(d, _):
    if hold:
      tau = cfg.kp * (home - d.qpos[qadr]) - cfg.kd * d.qvel[dadr]
      d = d.replace(ctrl=jnp.zeros_like(d.ctrl).at[act].set(jnp.clip(tau, -cfg.torque_limit, cfg.torque_limit)))
    return mjx.step(model, d), None

  def one_robot(d):
    def control_step(d, _):
      return jax.lax.scan(physics_step, d, None, length=substeps)[0], None
    return jax.lax.scan(control_step, d, None, length=k)[0]

  fn = jax.jit(jax.vmap(one_robot), donate_argnums=0)
  m = timing.measure(fn, data, repeats=opts.repeats, min_repeat_s=opts.min_repeat_s)
  q = m.state.qpos
  row = {"row": "ceiling_hold" if hold else "ceiling", "num_envs": n, "substeps": substeps, "chunk": k,
         "physics_steps_per_s": n * k * substeps / m.call_s, "finite": bool(jnp.all(jnp.isfinite(q))),
         **_rate_fields(m, n * k)}
  if hold:
    row["mean_height_m"] = float(jnp.mean(q[:, 2]))
  return row


def ceiling_hold(n: int, opts: Options) -> Dict[str, Any]:
  return ceiling(n, opts, hold=True)


# ----- 2. env -----------------------------------------------------------------------
def env_chunk_fn(env, n: int, k: int, hold: bool = False):
  """jit((state, key) -> (state, key)): K vmapped env steps under uniform random actions
  (hold: zero actions, i.e. the PD targets at the home pose)."""

  def chunk(carry):
    def body(c, _):
      s, key = c
      key, ka = jax.random.split(key)
      a = jnp.zeros((n, env.action_size)) if hold else jax.random.uniform(
          ka, (n, env.action_size), minval=-1.0, maxval=1.0)
      return (jax.vmap(env.step)(s, a), key), None
    return jax.lax.scan(body, carry, None, length=k)[0]

  return jax.jit(chunk, donate_argnums=0)


def env(n: int, opts: Options, row: str = "env", device: Optional[jax.Device] = None,
        hold: bool = False) -> Dict[str, Any]:
  """The env row; with `device` (e.g. the host CPU on a GPU machine) everything runs there.
  hold=True (row `env_hold`): no fault, zero actions."""
  if hold:
    opts = dataclasses.replace(opts, fault="none")
  with (jax.default_device(device) if device is not None else contextlib.nullcontext()):
    e = AutoReset(QuadrupedEnv(opts.env_config()))
    state = _reset_batch(e, n, opts.seed)
    k = opts.env_steps_per_iter
    m = timing.measure(env_chunk_fn(e, n, k, hold), (state, jax.random.PRNGKey(opts.seed + 1)),
                       repeats=opts.repeats, min_repeat_s=opts.min_repeat_s)
  s = m.state[0]
  return {"row": row, "num_envs": n, "chunk": k, "fault": opts.fault,
          "platform": next(iter(s.obs.devices())).platform,
          # of the last step: done = fell | diverged | time limit, so all robots of a hold row that
          # started together are done when its step count is a multiple of the episode's
          "done_rate": float(jnp.mean(s.done)), "fell_rate": float(jnp.mean(s.metrics["fell"])),
          "nonfinite_rate": float(jnp.mean(s.metrics["nonfinite"])),
          "truncation_rate": float(jnp.mean(s.info["truncation"])),
          "finite": bool(jnp.all(jnp.isfinite(s.obs))),
          **({"mean_height_m": float(jnp.mean(s.pipeline_state.qpos[:, 2]))} if hold else {}),
          **_rate_fields(m, n * k)}


def env_hold(n: int, opts: Options) -> Dict[str, Any]:
  return env(n, opts, row="env_hold", hold=True)


# ----- 3. rollout -------------------------------------------------------------------
def rollout_fn(trainer: Trainer):
  k = trainer.train_config.env_steps_per_iter

  def chunk(ts):
    return jax.lax.scan(functools.partial(collect_learn.env_step, trainer), ts, jnp.arange(k))[0]

  return jax.jit(chunk, donate_argnums=0)


def rollout(n: int, opts: Options) -> Dict[str, Any]:
  trainer = Trainer(opts.env_config(), TD3Config(), opts.train_config(n))
  ts = trainer.init(jax.random.PRNGKey(opts.seed))
  k = opts.env_steps_per_iter
  m = timing.measure(rollout_fn(trainer), ts, repeats=opts.repeats, min_repeat_s=opts.min_repeat_s)
  return {"row": "rollout", "num_envs": n, "chunk": k, "buffer_size": opts.buffer_size,
          "buffer_filled": _buffer_rows(m.state.buffer), **_rate_fields(m, n * k)}


# ----- 4. training ------------------------------------------------------------------
def _fill_buffer(trainer: Trainer):
  """before_timing hook: iterate until the updates branch (buffer >= batch) is what runs."""
  tc = trainer.train_config

  def hook(compiled, out):
    ts = out[0]
    per_iter = tc.num_envs * tc.env_steps_per_iter
    for _ in range(math.ceil(max(tc.batch_size - _buffer_rows(ts.buffer), 0) / per_iter)):
      out = compiled(out[0])
    return out

  return hook


def training(n: int, opts: Options, updates_per_iter: Optional[int] = None,
             buffer_size: Optional[int] = None, row: str = "training") -> Dict[str, Any]:
  g = updates_per_iter or opts.updates_per_iter
  tc = opts.train_config(n, updates_per_iter=g, buffer_size=buffer_size or opts.buffer_size)
  trainer = Trainer(opts.env_config(), TD3Config(), tc)
  ts = trainer.init(jax.random.PRNGKey(opts.seed))
  state_mib = tree_mib(ts)
  m = timing.measure(trainer.iteration, ts, repeats=opts.repeats, min_repeat_s=opts.min_repeat_s,
                     select=lambda out: out[0], before_timing=_fill_buffer(trainer))
  ts, metrics = m.state
  if _buffer_rows(ts.buffer) < tc.batch_size:
    raise RuntimeError("training row timed the no-update branch (buffer smaller than a batch)")
  k = tc.env_steps_per_iter
  return {"row": row, "num_envs": n, "chunk": k, "updates_per_iter": g, "batch_size": tc.batch_size,
          "buffer_size": tc.buffer_size, "updates_per_env_step": g / (n * k),
          "updates_per_s": g / m.call_s, "samples_per_s": g * tc.batch_size / m.call_s,
          "critic_loss": float(metrics["td3/critic_loss"]), "state_mib": state_mib,
          **_rate_fields(m, n * k), **{f"device_{k_}": v for k_, v in timing.device_memory().items()}}


def _buffer_rows(buf) -> int:
  """Transitions held, summed over the replay rings (the Trainer keeps one per shard)."""
  return int(jnp.sum(buf.size))


def tree_mib(tree) -> float:
  return sum(x.size * jnp.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree)) / 2**20
