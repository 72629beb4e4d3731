"""Makes Brax 0.14.2's trainers run on jax >= 0.10 and on our env (benchmarks only, not the package).

Brax 0.14.2 (`brax/training/agents/{sac,ppo}/train.py`, `brax/training/pmap.py`) calls
`jax.device_put_replicated(tree, devices)`, which jax 0.10 removed. Brax expects what the old
function returned: every leaf stacked along a new leading axis of length len(devices), one slice
per device, so that `jax.pmap` takes it as a per-device argument and brax's `_unpmap`
(`x.addressable_shards[0].data.squeeze(0)`) reads slice 0 back.

`install()` defines that function on the `jax` module if it is missing; call it BEFORE the
trainers run (importing them is fine either way: they look the name up at call time).

`brax_env(env_config)` is the env Brax trains and evaluates on: `QuadrupedEnv` under
`KeepMetrics`, since Brax's `EvalWrapper` adds `metrics['reward']` at reset and `EpisodeWrapper`
scans `step` with the state as carry, so `step` must keep every metric key it is given
(`QuadrupedEnv.step` builds a fresh metrics dict: "carry input and carry output must have the
same pytree structure").
"""
from __future__ import annotations

from typing import Any, Sequence

import jax
import numpy as np
from brax.envs.base import Wrapper

from mjx_quad.config import EnvConfig
from mjx_quad.sim.env import QuadrupedEnv


def device_put_replicated(tree: Any, devices: Sequence[jax.Device]) -> Any:
  """Stacks each leaf len(devices) times along a new axis 0, slice i on devices[i]."""
  devices = list(devices)
  if not devices:
    raise ValueError("device_put_replicated needs at least one device")
  mesh = jax.sharding.Mesh(np.array(devices), ("i",))
  sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("i"))

  def put(x):
    x = jax.numpy.asarray(x)
    shards = [jax.device_put(x[None], d) for d in devices]
    return jax.make_array_from_single_device_arrays((len(devices),) + x.shape, sharding, shards)

  return jax.tree.map(put, tree)


def install() -> bool:
  """Adds `jax.device_put_replicated` where jax lacks it; True if it had to."""
  if hasattr(jax, "device_put_replicated"):
    return False
  jax.device_put_replicated = device_put_replicated
  return True


class KeepMetrics(Wrapper):
  """Keeps metric keys that wrappers add (Brax's EvalWrapper adds 'reward') through `step`."""

  def step(self, state, action):
    nxt = self.env.step(state, action)
    return nxt.replace(metrics={**state.metrics, **nxt.metrics})


def brax_env(env_config: EnvConfig) -> Wrapper:
  return KeepMetrics(QuadrupedEnv(env_config))
