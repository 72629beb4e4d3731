"""Running mean/var: batch-wise (Chan) combination equals the statistics of the concatenation."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad.agent import normalizer


def test_init():
  s = normalizer.init(4)
  np.testing.assert_array_equal(s.mean, np.zeros(4))
  np.testing.assert_array_equal(s.var, np.ones(4))
  assert 0 < float(s.count) < 1e-3 and s.mean.dtype == jnp.float32


def test_update_over_batches_matches_numpy_concat():
  rng = np.random.default_rng(0)
  scale = np.array([1.0, 10.0, 0.1, 3.0])
  shift = np.array([5.0, -2.0, 0.0, 100.0])
  batches = [rng.normal(size=(n, 4)) * scale + shift for n in (50, 1, 300, 17, 128)]
  update = jax.jit(normalizer.update)
  s = normalizer.init(4)
  for b in batches:
    s = update(s, jnp.asarray(b, jnp.float32))
  allx = np.concatenate(batches)
  np.testing.assert_allclose(s.mean, allx.mean(0), rtol=1e-4, atol=1e-4)
  np.testing.assert_allclose(s.var, allx.var(0), rtol=1e-3)
  np.testing.assert_allclose(s.count, len(allx), rtol=1e-6)


def test_update_flattens_leading_axes():
  x = np.random.default_rng(1).normal(size=(3, 5, 2))
  s = normalizer.update(normalizer.init(2), jnp.asarray(x, jnp.float32))
  np.testing.assert_allclose(s.mean, x.reshape(-1, 2).mean(0), rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(s.var, x.reshape(-1, 2).var(0), rtol=1e-3)


def test_normalize_formula_and_clip():
  s = normalizer.RunningStats(mean=jnp.array([1.0, -2.0]), var=jnp.array([4.0, 0.25]), count=jnp.float32(10.0))
  x = jnp.array([[3.0, -2.0], [1.0, 10.0], [-100.0, -2.5]])
  z = np.asarray(normalizer.normalize(s, x, clip=5.0))
  expected = np.array([[2.0 / np.sqrt(4 + 1e-8), 0.0], [0.0, 5.0], [-5.0, -0.5 / np.sqrt(0.25 + 1e-8)]])
  np.testing.assert_allclose(z, expected, rtol=1e-6)
