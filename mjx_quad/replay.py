"""Ring replay buffer of transitions, a pytree that lives on the device.

Insertion scatters a batch at rows `(insert_pos + arange(N)) % capacity`, so a
full buffer costs O(N) per insert (no `jnp.roll` of the whole array). Sampling
is uniform over the rows written so far, as one gather of any leading shape,
e.g. `(G, B)` for G scanned minibatches of size B.
"""
from __future__ import annotations

import math

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Transition:
  """One step of experience; every field has the same leading batch axes.

  terminated: float32, 1.0 = the episode ended in failure (a fall): no bootstrap.
  truncated: float32, 1.0 = time limit: bootstrap from `next_obs`, which is the
    true final observation (not the reset one).
  """
  obs: jax.Array
  action: jax.Array
  reward: jax.Array
  next_obs: jax.Array
  terminated: jax.Array
  truncated: jax.Array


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


def nbytes(buf: ReplayBuffer) -> int:
  """Bytes held by `buf.data`, from shapes and dtypes (no device sync)."""
  return sum(math.prod(x.shape) * jnp.dtype(x.dtype).itemsize for x in jax.tree.leaves(buf.data))
