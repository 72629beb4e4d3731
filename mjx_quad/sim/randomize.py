"""Domain randomization in MJX: one robot's draw (`sample`), and its effect on the model, the
motor, the action's timing, the sensors and the torso (pure functions; vmapped with the env).

The draw is made at every reset and carried in `state.info['dr']`; the model fields it changes
are built per robot inside the step (`model`), so a vmapped batch steps each robot's own
physics. What each DRConfig field means is in its docstring (mjx_quad/dr_config.py).
"""
from __future__ import annotations

from typing import Dict, Tuple

import jax
import jax.numpy as jnp

from mjx_quad.config import OBS_NOISE_SCALE, DRConfig

Params = Dict[str, jax.Array]


def _u(key, rng: Tuple[float, float], shape=()) -> jax.Array:
  lo, hi = rng
  if lo == hi:  # a fixed value: no draw, the same number on every robot
    return jnp.full(shape, lo, jnp.float32)
  return jax.random.uniform(key, shape, jnp.float32, lo, hi)


def latency_substeps(cfg: DRConfig, physics_dt: float) -> Tuple[int, int]:
  """(lo, hi) latency in whole physics steps."""
  return tuple(int(round(x / physics_dt)) for x in cfg.latency_s)


def action_lags(cfg: DRConfig, physics_dt: float, substeps: int) -> int:
  """How many previous actions a robot must remember: the largest latency's control steps."""
  return -(-latency_substeps(cfg, physics_dt)[1] // substeps)


def sample(cfg: DRConfig, key: jax.Array, nj: int, physics_dt: float) -> Params:
  """One robot's draw (arrays only, so the batch's draws stack)."""
  k = jax.random.split(key, 14)
  lat = latency_substeps(cfg, physics_dt)
  return {
      "friction": _u(k[0], cfg.friction),
      "mass_scale": _u(k[1], cfg.mass_scale),
      "torso_mass_add": _u(k[2], cfg.torso_mass_add),
      "com_offset": _u(k[3], (-cfg.com_offset, cfg.com_offset), (3,)),
      "damping_scale": _u(k[4], cfg.damping_scale, (nj,)),
      "armature_scale": _u(k[5], cfg.armature_scale, (nj,)),
      "frictionloss_scale": _u(k[6], cfg.frictionloss_scale, (nj,)),
      "motor_strength": _u(k[7], cfg.motor_strength, (nj,)),
      "kp_scale": _u(k[8], cfg.kp_scale, (nj,)),
      "kd_scale": _u(k[9], cfg.kd_scale, (nj,)),
      "latency": (jnp.full((), lat[0], jnp.int32) if lat[0] == lat[1] else
                  jax.random.randint(k[10], (), lat[0], lat[1] + 1, jnp.int32)),
      # the first kick falls in [0, interval]: robots are not pushed in lockstep
      "push_t": _u(k[11], (0.0, 1.0)) * _u(k[12], cfg.push_interval_s),
  }


def model(mjx_model, p: Params, torso: int, dadr: jax.Array):
  """The model of one robot under its draw (mjx.Model fields replaced; vmapped, one per robot)."""
  m = mjx_model
  mass = m.body_mass * p["mass_scale"]
  mass = mass.at[torso].add(p["torso_mass_add"])
  inertia = m.body_inertia * p["mass_scale"]
  return m.replace(
      geom_friction=m.geom_friction.at[:, 0].multiply(p["friction"]),
      body_mass=mass, body_inertia=inertia,
      body_ipos=m.body_ipos.at[torso].add(p["com_offset"]),
      dof_damping=m.dof_damping.at[dadr].multiply(p["damping_scale"]),
      dof_armature=m.dof_armature.at[dadr].multiply(p["armature_scale"]),
      dof_frictionloss=m.dof_frictionloss.at[dadr].multiply(p["frictionloss_scale"]))


def delayed_action(action: jax.Array, past: jax.Array, latency: jax.Array, i: jax.Array,
                   substeps: int) -> jax.Array:
  """The action acting at physics substep i of this control step under `latency` substeps:
  the newest one computed at least `latency` substeps before; past[l-1] is the action of l
  control steps ago (newest first)."""
  lag = jnp.where(latency > i, (latency - i + substeps - 1) // substeps, 0)
  return jnp.concatenate([action[None], past])[jnp.minimum(lag, past.shape[0])]


def add_noise(cfg: DRConfig, key: jax.Array, measured: Dict[str, jax.Array]) -> Dict[str, jax.Array]:
  """Uniform sensor noise (OBS_NOISE_SCALE * noise_level) on the measured quantities."""
  if cfg.noise_level == 0:
    return measured
  out = dict(measured)
  for i, name in enumerate(sorted(n for n in measured if n in OBS_NOISE_SCALE)):
    x = measured[name]
    out[name] = x + cfg.noise_level * OBS_NOISE_SCALE[name] * jax.random.uniform(
        jax.random.fold_in(key, i), x.shape, x.dtype, -1.0, 1.0)
  return out


def push(cfg: DRConfig, key: jax.Array, qvel: jax.Array, push_t: jax.Array,
         t: jax.Array) -> Tuple[jax.Array, jax.Array]:
  """A horizontal kick of the torso once its time has come: (qvel, the next kick's time)."""
  if cfg.push_speed == (0.0, 0.0):
    return qvel, push_t
  k_dir, k_speed, k_next = jax.random.split(key, 3)
  due = t >= push_t
  theta = jax.random.uniform(k_dir, (), minval=0.0, maxval=2 * jnp.pi)
  speed = _u(k_speed, cfg.push_speed)
  kick = speed * jnp.stack([jnp.cos(theta), jnp.sin(theta)])
  qvel = qvel.at[0:2].add(jnp.where(due, kick, 0.0))
  return qvel, jnp.where(due, push_t + _u(k_next, cfg.push_interval_s), push_t)
