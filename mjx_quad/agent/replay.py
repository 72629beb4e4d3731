"""Ring replay buffer of transitions, a pytree that lives on the device.

Insertion scatters a batch at rows `(insert_pos + arange(N)) % capacity`, so a
full buffer costs O(N) per insert (no `jnp.roll` of the whole array). Sampling
is uniform over the rows written so far, as one gather of any leading shape,
e.g. `(G, B)` for G scanned minibatches of size B.

n-step sampling (`sample_nstep`) needs no extra storage: every insert writes one row per robot in
robot order, so a robot's next transition lies `stride` (= the robots of one insert) rows after
its last one, modulo the capacity, whatever the capacity.
"""
from __future__ import annotations

import math
from typing import Optional

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Transition:
  """One step of experience; every field has the same leading batch axes.

  terminated: float32, 1.0 = the episode ended in failure (a fall): no bootstrap.
  truncated: float32, 1.0 = time limit: bootstrap from `next_obs`, which is the
    true final observation (not the reset one).
  steps: None for a stored (one-step) transition; in an n-step sample (`sample_nstep`), the
    number of steps k (1..n) that `reward` sums, so the target bootstraps with gamma^k.
  """
  obs: jax.Array
  action: jax.Array
  reward: jax.Array
  next_obs: jax.Array
  terminated: jax.Array
  truncated: jax.Array
  steps: Optional[jax.Array] = None


@flax.struct.dataclass
class ReplayBuffer:
  """`data` has leading axis `capacity`; rows [0, size) are valid."""
  data: Transition
  insert_pos: jax.Array  # int32 scalar: the next row to write
  size: jax.Array  # int32 scalar: rows written, saturates at capacity
  capacity: int = flax.struct.field(pytree_node=False)


def init(example: Transition, capacity: int) -> ReplayBuffer:
  """An empty buffer; `example` is ONE unbatched transition (shapes/dtypes only)."""
  if capacity <= 0:
    raise ValueError(f"capacity must be > 0, got {capacity!r}")
  data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.result_type(x)), example)
  return ReplayBuffer(data=data, insert_pos=jnp.int32(0), size=jnp.int32(0), capacity=capacity)


def insert(buf: ReplayBuffer, batch: Transition) -> ReplayBuffer:
  """Writes `batch` at the ring position, overwriting the oldest rows.

  `batch` may have any leading batch axes (e.g. [K, N]); they are flattened to
  one axis of static length M <= capacity.
  """
  flat = jax.tree.map(lambda d, b: jnp.reshape(b, (-1,) + d.shape[1:]), buf.data, batch)
  m = jax.tree.leaves(flat)[0].shape[0]
  if m > buf.capacity:
    raise ValueError(f"batch of {m} transitions exceeds capacity {buf.capacity}")
  idx = (buf.insert_pos + jnp.arange(m, dtype=jnp.int32)) % buf.capacity
  data = jax.tree.map(lambda d, b: d.at[idx].set(b.astype(d.dtype), unique_indices=True), buf.data, flat)
  return buf.replace(
      data=data,
      insert_pos=(buf.insert_pos + m) % buf.capacity,
      size=jnp.minimum(buf.size + m, buf.capacity).astype(jnp.int32),
  )


def sample(buf: ReplayBuffer, key: jax.Array, shape: tuple[int, ...]) -> Transition:
  """Uniform draw with replacement from rows [0, size); leading dims = `shape`.

  An empty buffer returns copies of row 0 (zeros).
  """
  idx = jax.random.randint(key, tuple(shape), 0, jnp.maximum(buf.size, 1))
  return jax.tree.map(lambda d: d[idx], buf.data)


def sample_nstep(buf: ReplayBuffer, key: jax.Array, shape: tuple[int, ...], n: int, stride: int,
                 gamma) -> Transition:
  """Uniform n-step transitions from rows [0, size), leading dims = `shape`.

  For a drawn row (robot r at step t) the row `j * stride` later holds r's step t + j. The sample
  sums k rewards, sum_{j<k} gamma^j r_{t+j}, where k is n, or fewer when the episode ends first
  (the first step with `terminated` or `truncated` is the last one summed: the robot's next row
  is a fresh episode) or when the buffer holds no later step yet; `next_obs`, `terminated` and
  `truncated` are those of step t + k - 1 and `steps` = k, so the TD target is
  reward + gamma^k (1 - terminated) Q'(next_obs). Rows are drawn among those with n - 1 younger
  steps written, while there are any. `gamma` may be traced (a learner's own). n = 1 is `sample`
  with `steps` = 1.
  """
  if n < 1:
    raise ValueError(f"n-step sampling needs n >= 1, got {n!r}")
  if stride < 1:
    raise ValueError(f"n-step sampling needs stride (robots per insert) >= 1, got {stride!r}")
  young = (n - 1) * stride
  size = jnp.maximum(buf.size, 1)
  # age 0 = the newest row; ages >= young have all n steps written (while none do: every row)
  lo = jnp.where(size > young, young, 0)
  age = lo + jax.random.randint(key, tuple(shape), 0, jnp.maximum(size - lo, 1))
  j = jnp.arange(n, dtype=jnp.int32)
  ages = age[..., None] - j * stride                                   # shape + (n,)
  rows = (buf.insert_pos - 1 - ages) % buf.capacity                  # shape + (n,)
  d = buf.data  # only the per-step scalars are read for all n steps; obs, action, next_obs once
  done = jnp.maximum(d.terminated[rows], d.truncated[rows])
  ended_before = jnp.cumsum(done, axis=-1) - done                     # dones strictly before step j
  used = ((ended_before == 0) & (ages >= 0)).astype(jnp.float32)      # steps summed: a prefix
  gamma = jnp.asarray(gamma, jnp.float32)
  reward = jnp.sum(used * gamma ** j.astype(jnp.float32) * d.reward[rows], axis=-1)
  steps = jnp.sum(used, axis=-1)
  first = rows[..., 0]
  last = jnp.take_along_axis(rows, (steps - 1).astype(jnp.int32)[..., None], axis=-1)[..., 0]
  return Transition(obs=d.obs[first], action=d.action[first], reward=reward, next_obs=d.next_obs[last],
                    terminated=d.terminated[last], truncated=d.truncated[last], steps=steps)


def nbytes(buf: ReplayBuffer) -> int:
  """Bytes held by `buf.data`, from shapes and dtypes (no device sync)."""
  return sum(math.prod(x.shape) * jnp.dtype(x.dtype).itemsize for x in jax.tree.leaves(buf.data))
