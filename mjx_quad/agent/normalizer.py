"""Running observation mean/variance, combined batch by batch (Chan et al.).

The state starts at mean 0, var 1 with a tiny pseudo-count, so `normalize` is
the identity-ish before the first `update` and never divides by zero.
"""
from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

_INIT_COUNT = 1e-4
_EPS = 1e-8


@flax.struct.dataclass
class RunningStats:
  mean: jax.Array  # [D] float32
  var: jax.Array  # [D] float32, population variance
  count: jax.Array  # float32 scalar: samples seen (+ the pseudo-count)


def init(dim: int) -> RunningStats:
  return RunningStats(
      mean=jnp.zeros((dim,), jnp.float32),
      var=jnp.ones((dim,), jnp.float32),
      count=jnp.float32(_INIT_COUNT),
  )


def update(stats: RunningStats, x: jax.Array) -> RunningStats:
  """Folds the rows of `x` ([N, D], or any leading axes over D) into `stats`."""
  x = jnp.reshape(x, (-1, stats.mean.shape[0])).astype(jnp.float32)
  n = jnp.float32(x.shape[0])
  b_mean = jnp.mean(x, axis=0)
  b_var = jnp.var(x, axis=0)
  total = stats.count + n
  delta = b_mean - stats.mean
  mean = stats.mean + delta * (n / total)
  m2 = stats.var * stats.count + b_var * n + jnp.square(delta) * (stats.count * n / total)
  return RunningStats(mean=mean, var=m2 / total, count=total)


def normalize(stats: RunningStats, x: jax.Array, clip: float = 10.0) -> jax.Array:
  """(x - mean) / sqrt(var + 1e-8), clipped to [-clip, clip]; broadcasts over leading axes."""
  z = (x - stats.mean) / jnp.sqrt(stats.var + _EPS)
  return jnp.clip(z, -clip, clip)
