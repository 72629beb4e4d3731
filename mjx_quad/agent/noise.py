"""Per-robot exploration noise: Ornstein-Uhlenbeck, Gaussian, or mixed scales.

* 'ou': x <- x - ou_theta * x + sigma * N(0, 1); eps = x (the seed's discrete
  OU with unit step and zero mean).
* 'gaussian': eps = sigma * N(0, 1), sigma = expl_sigma for every robot.
* 'mixed': as 'gaussian', but each robot's sigma is drawn log-uniform in
  [sigma_min, sigma_max] at init and redrawn when its episode ends (FastTD3).
"""
from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from mjx_quad.agent import hparams
from mjx_quad.config import TD3Config


@flax.struct.dataclass
class NoiseState:
  x: jax.Array  # [N, A] OU state (stays zero unless exploration == 'ou')
  sigma: jax.Array  # [N] per-robot scale



def _draw_sigma(key: jax.Array, num_envs: int, cfg: TD3Config, hp) -> jax.Array:
  if cfg.exploration == "mixed":
    lo, hi = jnp.log(hp.sigma_min), jnp.log(hp.sigma_max)
    return jnp.exp(jax.random.uniform(key, (num_envs,), minval=lo, maxval=hi))
  return jnp.full((num_envs,), hp.expl_sigma, jnp.float32)


def init(key: jax.Array, num_envs: int, action_dim: int, cfg: TD3Config, hp=None) -> NoiseState:
  sigma = _draw_sigma(key, num_envs, cfg, hparams.resolve(cfg, hp))
  return NoiseState(x=jnp.zeros((num_envs, action_dim), jnp.float32), sigma=sigma)


def sample(state: NoiseState, key: jax.Array, cfg: TD3Config, hp=None) -> tuple[NoiseState, jax.Array]:
  """One noise step: (new state, eps [N, A])."""
  n = jax.random.normal(key, state.x.shape, state.x.dtype)
  scaled = state.sigma[:, None] * n
  if cfg.exploration == "ou":
    x = state.x - hparams.resolve(cfg, hp).ou_theta * state.x + scaled
    return state.replace(x=x), x
  return state, scaled


def reset(state: NoiseState, done: jax.Array, key: jax.Array, cfg: TD3Config, hp=None) -> NoiseState:
  """Zeros the OU state of robots with `done` [N] set; for 'mixed', redraws their sigma."""
  done = done.astype(bool)
  x = jnp.where(done[:, None], jnp.zeros_like(state.x), state.x)
  sigma = state.sigma
  if cfg.exploration == "mixed":
    sigma = jnp.where(done, _draw_sigma(key, sigma.shape[0], cfg, hparams.resolve(cfg, hp)), sigma)
  return NoiseState(x=x, sigma=sigma)
