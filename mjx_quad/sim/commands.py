"""Velocity commands, drawn per robot (mjx_quad/command_config.py's CommandConfig): at reset, and again
each time the robot's next draw time comes, or read off a fixed schedule (an eval's). Pure functions
of a key and the time; the env vmaps them."""
from __future__ import annotations

import dataclasses
from typing import Tuple

import jax
import jax.numpy as jnp

from mjx_quad.command_config import CommandConfig


def sample(cfg: CommandConfig, key: jax.Array) -> jax.Array:
  """One command (vx, vy, yaw rate): uniform in the ranges, or (0, 0, 0) with probability zero_share."""
  k_u, k_zero = jax.random.split(key)
  cmd = jax.random.uniform(k_u, (3,), minval=jnp.asarray(cfg.lows), maxval=jnp.asarray(cfg.highs))
  return jnp.where(jax.random.uniform(k_zero) < cfg.zero_share, 0.0, cmd)


def next_time(cfg: CommandConfig, key: jax.Array, t: jax.Array) -> jax.Array:
  """When the command drawn at time t is drawn anew."""
  return t + jax.random.uniform(key, (), minval=cfg.resample_s[0], maxval=cfg.resample_s[1])


def update(cfg: CommandConfig, key: jax.Array, cmd: jax.Array, due_t: jax.Array,
           t: jax.Array) -> Tuple[jax.Array, jax.Array]:
  """(command, next draw time) at time t: a fresh draw once t has reached due_t, else unchanged."""
  k_cmd, k_t = jax.random.split(key)
  due = t >= due_t
  return (jnp.where(due, sample(cfg, k_cmd), cmd),
          jnp.where(due, next_time(cfg, k_t, t), due_t))


def schedule_at(schedule, t, xp=jnp):
  """A schedule's command at time t: its last segment ((t_start, vx, vy, yaw_rate), ...) that started
  at or before t (1 ms early counts: float32 sums of time steps drift)."""
  sched = xp.asarray(schedule, xp.float32 if xp is jnp else xp.float64)  # [S, 4]
  i = xp.clip(xp.sum(sched[:, 0] <= t + 1e-3) - 1, 0, sched.shape[0] - 1)
  return sched[i, 1:]


def scheduled(cfg: CommandConfig, t: jax.Array) -> jax.Array:
  """The command of cfg's schedule at time t."""
  return schedule_at(cfg.schedule, t, jnp)


def straight_ahead(env_cfg):
  """An EnvConfig whose commands, if it has any, are the one command (target_speed, 0, 0) for the
  whole episode unless it names a schedule: the straight walk the gait eval and the seed scenarios
  score a command policy on. Without commands: env_cfg itself."""
  c = env_cfg.commands
  if c is None or c.schedule:
    return env_cfg
  return dataclasses.replace(env_cfg, commands=dataclasses.replace(
      c, schedule=((0.0, env_cfg.target_speed, 0.0, 0.0),)))


def at_reset(cfg: CommandConfig, key: jax.Array) -> Tuple[jax.Array, jax.Array]:
  """(command, next draw time) of a robot at reset."""
  if cfg.schedule:
    return scheduled(cfg, jnp.zeros(())), jnp.full((), jnp.inf)
  k_cmd, k_t = jax.random.split(key)
  return sample(cfg, k_cmd), next_time(cfg, k_t, jnp.zeros(()))


def step(cfg: CommandConfig, key: jax.Array, cmd: jax.Array, due_t: jax.Array,
         t: jax.Array) -> Tuple[jax.Array, jax.Array]:
  """(command, next draw time) for the control step that starts at time t."""
  if cfg.schedule:
    return scheduled(cfg, t), due_t
  return update(cfg, key, cmd, due_t, t)
