"""Ring replay buffer: exact wrap-around contents, sampling only written rows, jit."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.agent import replay
from nstep_reference import history, nstep_return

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


def _fill(num_robots, num_steps, capacity, seed=0):
  reward, term, trunc = history(num_robots, num_steps, seed)
  ex = replay.Transition(obs=jnp.zeros(2), action=jnp.zeros(1), reward=jnp.float32(0),
                         next_obs=jnp.zeros(2), terminated=jnp.float32(0), truncated=jnp.float32(0))
  buf = replay.init(ex, capacity)
  for t in range(num_steps):
    ids = np.stack([np.arange(num_robots), np.full(num_robots, t)], axis=1).astype(np.float32)
    buf = replay.insert(buf, replay.Transition(
        obs=jnp.asarray(ids), action=jnp.asarray(ids[:, :1] * 0 + t), reward=jnp.asarray(reward[t]),
        next_obs=jnp.asarray(ids + np.array([0.0, 0.5], np.float32)),  # (robot, t + 0.5) = s_{t+1}
        terminated=jnp.asarray(term[t]), truncated=jnp.asarray(trunc[t])))
  return buf, reward, term, trunc


@pytest.mark.parametrize("capacity", [40, 37])  # a multiple of the robots per insert, and not
def test_nstep_sample_matches_the_returns_walked_by_hand(capacity):
  """Each n-step sample, identified by its obs (robot, step), equals the return computed by walking
  that robot's own history: sum_j gamma^j r up to n steps or the first fall / time limit, the last
  step's next_obs and flags, and the step count; rows come only from what the ring still holds."""
  N, T, n, gamma = 4, 23, 3, 0.9
  buf, reward, term, trunc = _fill(N, T, capacity)
  s = jax.jit(lambda k: replay.sample_nstep(buf, k, (5, 64), n, N, gamma))(jax.random.PRNGKey(3))
  obs, steps = np.asarray(s.obs).reshape(-1, 2), np.asarray(s.steps).reshape(-1)
  got_r, got_next = np.asarray(s.reward).reshape(-1), np.asarray(s.next_obs).reshape(-1, 2)
  got_term, got_trunc = np.asarray(s.terminated).reshape(-1), np.asarray(s.truncated).reshape(-1)
  seen = set()
  for i in range(obs.shape[0]):
    r, t = int(obs[i, 0]), int(obs[i, 1])
    seen.add((r, t))
    # the ring holds the last `capacity` rows written (row t * N + r), and n - 1 steps after t
    assert t * N + r >= T * N - capacity and t <= T - n, (r, t)
    want, k = nstep_return(reward, term, trunc, r, t, n, gamma)
    last = t + k - 1
    assert steps[i] == k
    np.testing.assert_allclose(got_r[i], want, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(got_next[i], [r, last + 0.5])
    assert got_term[i] == term[last, r] and got_trunc[i] == trunc[last, r]
  assert len(seen) >= 0.8 * (capacity - (n - 1) * N)  # most of the rows that qualify were drawn
  assert any(steps < n) and any(steps == n)


def test_nstep_sample_of_a_young_buffer_uses_the_steps_there_are():
  """With fewer than n steps in the ring the sample still holds only written rows, and sums
  only the steps written after it."""
  N, n = 3, 4
  buf, reward, term, trunc = _fill(N, 2, 64)  # two steps written
  s = replay.sample_nstep(buf, jax.random.PRNGKey(0), (200,), n, N, 1.0)
  obs, steps = np.asarray(s.obs), np.asarray(s.steps)
  assert set(obs[:, 1].astype(int)) <= {0, 1}
  assert len({tuple(o) for o in obs.astype(int)}) == 2 * N  # every written row, not just the oldest
  for i in range(obs.shape[0]):
    r, t = int(obs[i, 0]), int(obs[i, 1])
    k_max = 2 - t
    k = 1 if (t == 0 and (term[0, r] or trunc[0, r])) else k_max
    assert steps[i] == k, (r, t, steps[i])
  with pytest.raises(ValueError, match="n >= 1"):
    replay.sample_nstep(buf, jax.random.PRNGKey(0), (2,), 0, N, 0.9)


def test_td3_target_discounts_by_the_steps_summed():
  """y = r + gamma^k (1 - terminated) min Q': with k = 3 the bootstrap is gamma^2 times the
  one-step one (same nets, same noise key), and a stored transition (steps None) is one step."""
  from mjx_quad.agent import td3
  from mjx_quad.config import TD3Config
  cfg = TD3Config(gamma=0.9)
  nets = td3.make_networks(2, cfg)
  st = td3.init(jax.random.PRNGKey(0), 3, 2, nets, cfg)
  b = replay.Transition(obs=jnp.ones((4, 3)), action=jnp.zeros((4, 2)), reward=jnp.zeros(4),
                        next_obs=jnp.linspace(-1, 1, 12).reshape(4, 3), terminated=jnp.array([0., 0, 1, 0]),
                        truncated=jnp.zeros(4))
  k = jax.random.PRNGKey(1)
  one = td3.target_q(nets, st.target_actor_params, st.target_critic_params, b, k, cfg)
  three = td3.target_q(nets, st.target_actor_params, st.target_critic_params,
                       b.replace(reward=jnp.full(4, 2.0), steps=jnp.full(4, 3.0)), k, cfg)
  np.testing.assert_allclose(np.asarray(three), 2.0 + 0.81 * np.asarray(one), rtol=1e-5, atol=1e-6)
  assert float(one[2]) == 0.0  # a fall: no bootstrap
