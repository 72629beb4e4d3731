"""Exploration noise: OU recursion against numpy, per-robot reset, mixed scales."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad.agent import noise
from mjx_quad.config import TD3Config

N, A = 6, 3


def test_ou_recursion_matches_numpy():
  cfg = TD3Config(exploration="ou", expl_sigma=0.3, ou_theta=0.15)
  state = noise.init(jax.random.key(0), N, A, cfg)
  np.testing.assert_array_equal(state.x, np.zeros((N, A)))
  np.testing.assert_allclose(state.sigma, np.full(N, 0.3))
  x = np.zeros((N, A))
  sample = jax.jit(noise.sample, static_argnums=2)
  for k in jax.random.split(jax.random.key(1), 10):
    z = np.asarray(jax.random.normal(k, (N, A)))  # the documented draw
    x = x - 0.15 * x + 0.3 * z
    state, eps = sample(state, k, cfg)
    np.testing.assert_allclose(eps, x, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(state.x, x, rtol=1e-5, atol=1e-6)


def test_gaussian_is_white_and_stateless():
  cfg = TD3Config(exploration="gaussian", expl_sigma=0.2)
  state = noise.init(jax.random.key(0), N, A, cfg)
  k = jax.random.key(3)
  new, eps = noise.sample(state, k, cfg)
  np.testing.assert_allclose(eps, 0.2 * np.asarray(jax.random.normal(k, (N, A))), rtol=1e-6)
  np.testing.assert_array_equal(new.x, state.x)


def test_reset_zeros_only_done_robots():
  cfg = TD3Config(exploration="ou")
  state = noise.init(jax.random.key(0), N, A, cfg)
  for k in jax.random.split(jax.random.key(1), 3):
    state, _ = noise.sample(state, k, cfg)
  done = jnp.array([True, False, False, True, False, True])
  out = noise.reset(state, done, jax.random.key(2), cfg)
  x_before, x_after = np.asarray(state.x), np.asarray(out.x)
  assert np.all(x_before != 0)
  np.testing.assert_array_equal(x_after[[0, 3, 5]], 0.0)
  np.testing.assert_array_equal(x_after[[1, 2, 4]], x_before[[1, 2, 4]])
  np.testing.assert_array_equal(out.sigma, state.sigma)


def test_mixed_sigma_bounds_spread_and_redraw():
  cfg = TD3Config(exploration="mixed", sigma_min=0.05, sigma_max=0.5)
  n = 4000
  state = noise.init(jax.random.key(0), n, A, cfg)
  s = np.asarray(state.sigma)
  assert s.shape == (n,) and s.min() >= 0.05 * (1 - 1e-6) and s.max() <= 0.5 * (1 + 1e-6)
  # log-uniform: log sigma has mean (log 0.05 + log 0.5) / 2 and is spread over the range.
  assert abs(np.log(s).mean() - 0.5 * (np.log(0.05) + np.log(0.5))) < 0.05
  assert s.min() < 0.06 and s.max() > 0.45
  k = jax.random.key(5)
  _, eps = noise.sample(state, k, cfg)
  np.testing.assert_allclose(eps, s[:, None] * np.asarray(jax.random.normal(k, (n, A))), rtol=1e-5)
  done = np.zeros(n, bool)
  done[::2] = True
  out = noise.reset(state, jnp.asarray(done), jax.random.key(6), cfg)
  s2 = np.asarray(out.sigma)
  np.testing.assert_array_equal(s2[~done], s[~done])
  assert np.all(s2[done] != s[done])
  assert s2.min() >= 0.05 * (1 - 1e-6) and s2.max() <= 0.5 * (1 + 1e-6)


def test_non_mixed_reset_keeps_sigma():
  cfg = dataclasses.replace(TD3Config(), exploration="gaussian", expl_sigma=0.1)
  state = noise.init(jax.random.key(0), N, A, cfg)
  out = noise.reset(state, jnp.ones(N, bool), jax.random.key(1), cfg)
  np.testing.assert_allclose(out.sigma, np.full(N, 0.1))
