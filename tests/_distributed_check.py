"""Run by tests/test_distributed.py in a subprocess with 4 fake CPU devices:

  XLA_FLAGS=--xla_force_host_platform_device_count=4 python tests/_distributed_check.py

Builds one Trainer(num_shards=4), draws an initial state, and runs two iterations from it
twice: (b) the Trainer's plain jitted `_iteration` on one device, (a) the same Trainer after
`distributed.shard` over a 4-device mesh (same shard count, so the data layout and the random
streams are the same). Compares every leaf of the resulting TrainState and metrics, the
policy on sharded observations, and the placement and collectives of the sharded program.
Prints a JSON line of facts and 'OK' on success.

Tolerances. Everything is compared at atol 1e-5 / rtol 1e-4, except the MJX physics internals
(`env_state.pipeline_state`: constraint-solver forces, accelerations, ...), compared at 1e-3 /
1e-3: XLA's code for a batch of 2 robots per device rounds differently from that for 8 robots
(measured: 3e-6 on obs after 4 steps of the same robots, one device, batch 8 vs 2), and the
solver's internals amplify it (2.8e-4 seen on efc_aref). For the same reason the robots act at
random here (warm-up covers both iterations): with the policy acting, that rounding feeds the
actions and grows (1e-4 on obs after 2 iterations), and Adam's first steps (g / (|g| + eps))
amplify gradient rounding where g ~ 0 (5e-5 on a few weights). The policy itself is compared
separately, on sharded observations. Real layout bugs (a missing gradient all-reduce, local
obs statistics, robots written into another device's ring) differ by O(lr) to O(1).
"""
from __future__ import annotations

import json
import os
import re
import sys
import time

if "--xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

from mjx_quad.train import distributed, trainer as training  # noqa: E402
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig  # noqa: E402

TIGHT = (1e-5, 1e-4)    # atol, rtol
PHYSICS = (1e-3, 1e-3)  # env_state.pipeline_state (see the module docstring)
ITERS = 2


def main() -> int:
  assert jax.device_count() == 4, f"expected 4 fake devices, got {jax.device_count()}"
  tc = TrainConfig(num_envs=8, env_steps_per_iter=2, updates_per_iter=2, batch_size=16, buffer_size=64,
                   warmup_steps=10**9)
  trainer = training.Trainer(EnvConfig(fault="FR_knee:free@0.1", episode_steps=10), TD3Config(), tc,
                             num_shards=4)
  key = jax.random.PRNGKey(3)
  secs = {"plain": [], "sharded": []}

  # (b) first, before `shard` sets the Trainer's batch_sharding hook: one device. Committed to
  # device 0 like the iteration's outputs, so the plain jit compiles once.
  ts0 = jax.device_put(jax.jit(trainer._init)(key), jax.devices()[0])
  host0 = jax.device_get(ts0)
  plain_iter = jax.jit(trainer._iteration)
  ts_p = ts0
  for _ in range(ITERS):
    t0 = time.time()
    ts_p, m_p = jax.block_until_ready(plain_iter(ts_p))
    secs["plain"].append(round(time.time() - t0, 2))
  assert all(leaf.sharding.device_set == {jax.devices()[0]} for leaf in jax.tree.leaves(ts_p))
  ts_p, m_p = jax.device_get((ts_p, m_p))
  assert float(m_p["td3/critic_loss"]) > 0.0, "the TD3 update branch did not run"
  assert int(ts_p.agent.num_updates) == tc.updates_per_iter * ITERS

  # (a) sharded over 4 devices, from the same initial state placed on the mesh; the sharded
  # init draws that same state too
  mesh = distributed.make_mesh(4)
  shardings = distributed.shard(trainer, mesh)
  _compare("init", jax.device_get(trainer.init(key)), host0)
  ts = distributed.put(host0, shardings)
  for _ in range(ITERS):
    t0 = time.time()
    ts, m_s = jax.block_until_ready(trainer.iteration(ts))
    secs["sharded"].append(round(time.time() - t0, 2))
  assert trainer.num_traces == 2, trainer.num_traces  # plain + sharded: no retrace

  # placement of the sharded result
  devs = set(jax.devices())
  obs_sh = ts.env_state.obs.sharding
  assert set(obs_sh.device_set) == devs and not obs_sh.is_fully_replicated, obs_sh
  assert len({str(s.index) for s in ts.env_state.obs.addressable_shards}) == 4
  for leaf in jax.tree.leaves((ts.buffer, ts.noise, ts.env_state)):
    assert leaf.sharding.spec == P("d"), leaf.sharding
    assert leaf.addressable_shards[0].data.shape[0] == leaf.shape[0] // 4, (leaf.shape, leaf.sharding)
  assert ts.buffer.data.obs.addressable_shards[0].data.shape[:2] == (1, tc.buffer_size // 4)
  for leaf in jax.tree.leaves((ts.agent, ts.obs_stats, ts.rng, ts.recent_returns, ts.iteration, m_s)):
    assert leaf.sharding.is_fully_replicated and set(leaf.sharding.device_set) == devs, leaf.sharding

  # the compiled program: gradients all-reduced; all-gathers only of per-robot scalars (the
  # finished-episode mask and returns for the recent ring), none of the buffer or minibatch
  hlo = trainer.iteration.lower(ts).compile().as_text()
  coll = {op: len(re.findall(rf" {op}(?:-start)?\(", hlo))
          for op in ("all-reduce", "all-gather", "all-to-all", "collective-permute", "reduce-scatter")}
  assert coll["all-reduce"] > 0, coll
  for shape in re.findall(r"= \(?(\w+\[[\d,]*\])[^=]* all-gather(?:-start)?\(", hlo):
    n = int(np.prod([int(v) for v in re.findall(r"\d+", shape.split("[")[1])] or [1]))
    assert n <= 2 * tc.num_envs, f"unexpected all-gather of {shape}"

  # the policy on sharded observations with replicated params = the one-device policy
  policy = jax.jit(trainer.policy)
  act_s = policy(ts.agent.actor_params, ts.obs_stats, ts.env_state.obs)
  assert act_s.sharding.spec == P("d"), act_s.sharding
  host = jax.device_get(ts)
  act_p = policy(*jax.device_put(
      (host.agent.actor_params, host.obs_stats, host.env_state.obs), jax.devices()[0]))
  _compare("policy", jax.device_get(act_s), jax.device_get(act_p))

  n_state = _compare("state", host, ts_p)
  n_metrics = _compare("metrics", jax.device_get(m_s), m_p)
  print(json.dumps({"seconds_per_iteration": secs, "state_leaves": n_state, "metric_leaves": n_metrics,
                    "collectives": coll, "devices": [str(d) for d in mesh.devices.flat]}))
  print("OK")
  return 0


def _compare(what, a, b) -> int:
  flat_a, tree_a = jax.tree_util.tree_flatten_with_path(a)
  flat_b, tree_b = jax.tree_util.tree_flatten_with_path(b)
  assert tree_a == tree_b, f"{what}: tree structures differ"
  bad = []
  for (path, x), (_, y) in zip(flat_a, flat_b):
    p = jax.tree_util.keystr(path)
    x, y = np.asarray(x), np.asarray(y)
    atol, rtol = PHYSICS if p.startswith(".env_state.pipeline_state") else TIGHT
    if x.shape != y.shape or x.dtype != y.dtype:
      bad.append(f"{p}: {x.shape}/{x.dtype} vs {y.shape}/{y.dtype}")
    elif np.issubdtype(x.dtype, np.inexact):
      if not np.allclose(x, y, atol=atol, rtol=rtol, equal_nan=True):
        ratio = np.nanmax(np.abs(x - y) / (atol + rtol * np.abs(y)))
        bad.append(f"{p}: max |diff| {np.nanmax(np.abs(x - y)):.3g} = {ratio:.3g} x tolerance")
    elif not np.array_equal(x, y):
      bad.append(f"{p}: {np.sum(x != y)} of {x.size} entries differ")
  assert not bad, f"{what}: sharded != unsharded at\n  " + "\n  ".join(bad)
  return len(flat_a)


if __name__ == "__main__":
  sys.exit(main())
