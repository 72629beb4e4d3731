"""Actor and twin-critic MLPs (flax.linen).

Parameter layout (what an exporter reads):

* `Actor`: `{'params': {'Dense_0': {'kernel': [in, h0], 'bias': [h0]}, ...,
  'Dense_L': {'kernel': [h_{L-1}, action_dim], 'bias': [action_dim]}}}`, with
  `Dense_i` in forward order: relu after every layer except the last, tanh after
  the last. `y = x @ kernel + bias`.
* `Critic`: same naming; input is `concat([obs, action], -1)`, the last layer
  has one output, squeezed. With `layer_norm`, `LayerNorm_i` follows `Dense_i`
  (before the relu) in every hidden layer.
* `TwinCritic`: `{'params': {'critics': <Critic params with a leading axis of 2
  on every leaf>}}`; `critic_params_at(params, i)` slices out critic i.
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class Actor(nn.Module):
  """obs [..., obs_dim] -> action [..., action_dim] in [-1, 1].

  dtype: the matmuls' compute dtype (e.g. bfloat16); parameters stay float32 and the output is
  float32.
  """
  hidden: Sequence[int]
  action_dim: int
  dtype: Any = jnp.float32
  input_dim: Optional[int] = None  # the actor's part of a longer obs (an asymmetric critic's)

  @nn.compact
  def __call__(self, obs: jax.Array) -> jax.Array:
    x = obs if self.input_dim is None else obs[..., :self.input_dim]
    for h in self.hidden:
      x = nn.relu(nn.Dense(h, dtype=self.dtype)(x))
    return jnp.tanh(nn.Dense(self.action_dim, dtype=self.dtype)(x).astype(jnp.float32))


class Critic(nn.Module):
  """(obs [..., O], action [..., A]) -> Q [...]. layer_norm: LayerNorm before each relu."""
  hidden: Sequence[int]
  layer_norm: bool = False
  dtype: Any = jnp.float32

  @nn.compact
  def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
    x = jnp.concatenate([obs, action], axis=-1)
    for h in self.hidden:
      x = nn.Dense(h, dtype=self.dtype)(x)
      if self.layer_norm:
        x = nn.LayerNorm(dtype=self.dtype)(x)
      x = nn.relu(x)
    return nn.Dense(1, dtype=self.dtype)(x)[..., 0].astype(jnp.float32)


class TwinCritic(nn.Module):
  """Two independently initialised critics: (obs, action) -> Q [2, ...]."""
  hidden: Sequence[int]
  layer_norm: bool = False
  dtype: Any = jnp.float32

  @nn.compact
  def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
    twin = nn.vmap(
        Critic,
        variable_axes={"params": 0},
        split_rngs={"params": True},
        in_axes=None,
        out_axes=0,
        axis_size=2,
    )
    return twin(self.hidden, self.layer_norm, self.dtype, name="critics")(obs, action)


def critic_params_at(twin_params: dict, i: int) -> dict:
  """The variables of critic `i` of a `TwinCritic`, usable with `Critic.apply`."""
  return {"params": jax.tree.map(lambda p: p[i], twin_params["params"]["critics"])}
