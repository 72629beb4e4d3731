"""Ring replay buffer: exact wrap-around contents, sampling only written rows, jit."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import replay

OBS, ACT = 3, 2


def _example():
  return replay.Transition(obs=jnp.zeros(OBS), action=jnp.zeros(ACT), reward=jnp.zeros(()),
                           next_obs=jnp.zeros(OBS), terminated=jnp.zeros(()), truncated=jnp.zeros(()))


def _batch(start: int, n: int):
  """n transitions whose every entry is its global insert index start..start+n-1."""
  i = jnp.arange(start, start + n, dtype=jnp.float32)
  return replay.Transition(obs=jnp.tile(i[:, None], (1, OBS)), action=jnp.tile(i[:, None], (1, ACT)),
                           reward=i, next_obs=jnp.tile(i[:, None] + 0.5, (1, OBS)),
                           terminated=i, truncated=i)


def test_init_shapes_and_nbytes():
  buf = replay.init(_example(), 7)
  assert buf.data.obs.shape == (7, OBS) and buf.data.action.shape == (7, ACT)
  assert buf.data.reward.shape == (7,) and buf.data.obs.dtype == jnp.float32
  assert int(buf.size) == 0 and int(buf.insert_pos) == 0 and buf.capacity == 7
  # 7 rows * (3 + 2 + 1 + 3 + 1 + 1) float32
  assert replay.nbytes(buf) == 7 * 11 * 4


@pytest.mark.parametrize("jit", [False, True])
def test_insert_wraps_with_exact_rows(jit):
  insert = jax.jit(replay.insert) if jit else replay.insert
  buf = replay.init(_example(), 5)
  buf = insert(buf, _batch(0, 3))
  assert int(buf.size) == 3 and int(buf.insert_pos) == 3
  np.testing.assert_array_equal(buf.data.reward, [0, 1, 2, 0, 0])
  buf = insert(buf, _batch(3, 3))  # indices 3, 4 -> rows 3, 4; index 5 wraps to row 0
  assert int(buf.size) == 5 and int(buf.insert_pos) == 1
  np.testing.assert_array_equal(buf.data.reward, [5, 1, 2, 3, 4])
  buf = insert(buf, _batch(6, 3))  # rows 1, 2, 3
  assert int(buf.size) == 5 and int(buf.insert_pos) == 4
  np.testing.assert_array_equal(buf.data.reward, [5, 6, 7, 8, 4])
  np.testing.assert_array_equal(buf.data.obs, np.tile(np.array([5, 6, 7, 8, 4.0])[:, None], (1, OBS)))
  np.testing.assert_array_equal(buf.data.next_obs[:, 0], [5.5, 6.5, 7.5, 8.5, 4.5])
  np.testing.assert_array_equal(buf.data.action[:, 1], [5, 6, 7, 8, 4])


def test_insert_full_capacity_batch_and_multi_axis():
  buf = replay.init(_example(), 4)
  buf = replay.insert(buf, _batch(0, 2))
  buf = replay.insert(buf, _batch(2, 4))  # N == capacity, starting mid-ring
  np.testing.assert_array_equal(buf.data.reward, [4, 5, 2, 3])
  # [K, N] leading axes are flattened in row-major order.
  kn = jax.tree.map(lambda x: x.reshape((2, 2) + x.shape[1:]), _batch(10, 4))
  buf = replay.insert(buf, kn)
  np.testing.assert_array_equal(buf.data.reward, [12, 13, 10, 11])
  with pytest.raises(ValueError):
    replay.insert(buf, _batch(0, 5))


def test_insert_uses_scatter_not_roll():
  buf = replay.init(_example(), 6)
  jaxpr = str(jax.make_jaxpr(replay.insert)(buf, _batch(0, 4)))
  assert "scatter" in jaxpr
  assert "concatenate" not in jaxpr  # what jnp.roll lowers to


def test_sample_only_written_rows_shape_and_jit():
  buf = replay.init(_example(), 100)
  buf = replay.insert(buf, _batch(0, 7))
  sample = jax.jit(replay.sample, static_argnums=2)
  out = sample(buf, jax.random.key(0), (4, 64))
  assert out.obs.shape == (4, 64, OBS) and out.reward.shape == (4, 64) and out.action.shape == (4, 64, ACT)
  r = np.asarray(out.reward)
  assert r.min() >= 0 and r.max() < 7
  assert set(np.unique(r)) == set(range(7))  # 256 uniform draws cover all 7 rows
  # Every field of a sampled transition comes from the same row.
  np.testing.assert_array_equal(out.obs[..., 0], r)
  np.testing.assert_array_equal(out.next_obs[..., 2], r + 0.5)
  np.testing.assert_array_equal(out.truncated, r)


def test_sample_after_wrap_is_roughly_uniform():
  buf = replay.init(_example(), 10)
  for s in range(0, 30, 6):
    buf = replay.insert(buf, _batch(s, 6))  # last 10 indices written: 20..29
  r = np.asarray(replay.sample(buf, jax.random.key(1), (20_000,)).reward)
  assert r.min() >= 20 and r.max() <= 29
  counts = np.bincount(r.astype(int) - 20, minlength=10)
  assert np.all(np.abs(counts - 2000) < 5 * np.sqrt(2000))
