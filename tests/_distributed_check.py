"""Run by tests/test_distributed.py in a subprocess with 4 fake CPU devices:

  XLA_FLAGS=--xla_force_host_platform_device_count=4 python tests/_distributed_check.py

Builds one Trainer(num_shards=4) and runs two iterations twice from the same initial state:
(a) sharded over a 4-device mesh by `distributed.shard`, (b) the same Trainer's plain jitted
`_iteration` on one device (same shard count, so the data layout and random streams are
the same). Compares every leaf of the TrainState and the metrics, and checks the placement
of the sharded result. Prints 'OK' (and a JSON line of facts) on success.
"""
from __future__ import annotations

import json
import re
import time
import os
import sys

if "--xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
  os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mjx_quad import distributed, training  # noqa: E402
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig  # noqa: E402

ATOL, RTOL = 1e-5, 1e-4
ITERS = 2


def _collectives(hlo: str):
  return {op: hlo.count(f" {op}(") + hlo.count(f" {op}-start(")
          for op in ("all-reduce", "all-gather", "all-to-all", "collective-permute", "reduce-scatter")}


def main() -> int:
  assert jax.device_count() == 4, f"expected 4 fake devices, got {jax.device_count()}"
  tc = TrainConfig(num_envs=8, env_steps_per_iter=2, updates_per_iter=2, batch_size=16, buffer_size=64,
                   warmup_steps=0)
  trainer = training.Trainer(EnvConfig(fault="FR_knee:free@0.1", episode_steps=10), TD3Config(), tc,
                             num_shards=4)
  key = jax.random.PRNGKey(3)
  plain_init = jax.jit(trainer._init)
  plain_iter = jax.jit(trainer._iteration)
  # (b) first, before `shard` sets the Trainer's batch_sharding hook: one device. Committed to
  # device 0 like the iteration's outputs, so the plain jit compiles once.
  ts0 = jax.device_put(plain_init(key), jax.devices()[0])
  host0 = jax.device_get(ts0)
  secs = {"sharded": [], "plain": []}
  ts_p = ts0
  for _ in range(ITERS):
    t0 = time.time()
    ts_p, m_p = jax.block_until_ready(plain_iter(ts_p))
    secs["plain"].append(round(time.time() - t0, 2))
  assert all(leaf.sharding.device_set == {jax.devices()[0]} for leaf in jax.tree.leaves(ts_p))
  ts_p, m_p = jax.device_get((ts_p, m_p))

  # (a) sharded over 4 devices, from the same initial state placed on the mesh; the sharded
  # init draws that same state too
  mesh = distributed.make_mesh(4)
  shardings = distributed.shard(trainer, mesh)
  _compare("init", jax.device_get(trainer.init(key)), host0)
  ts_s = distributed.put(host0, shardings)
  for _ in range(ITERS):
    t0 = time.time()
    ts_s, m_s = jax.block_until_ready(trainer.iteration(ts_s))
    secs["sharded"].append(round(time.time() - t0, 2))
  ts_s, m_s = jax.device_get((ts_s, m_s))
  assert float(m_p["td3/critic_loss"]) > 0.0, "the TD3 update branch did not run"
  assert int(ts_p.agent.num_updates) == 2 * ITERS
  n_state = _compare("state", ts_s, ts_p)
  n_metrics = _compare("metrics", m_s, m_p)

  # placement of the sharded result (re-run one iteration to keep device arrays)
  ts = trainer.iteration(trainer.init(key))[0]
  devs = set(jax.devices())
  obs_sh = ts.env_state.obs.sharding
  assert set(obs_sh.device_set) == devs and not obs_sh.is_fully_replicated, obs_sh
  assert len({str(s.index) for s in ts.env_state.obs.addressable_shards}) == 4
  for leaf in jax.tree.leaves(ts.buffer) + jax.tree.leaves(ts.noise) + jax.tree.leaves(ts.env_state):
    assert leaf.sharding.spec == jax.sharding.PartitionSpec("d"), leaf.sharding
    assert leaf.addressable_shards[0].data.shape[0] == leaf.shape[0] // 4, (leaf.shape, leaf.sharding)
  data0 = ts.buffer.data.obs
  assert data0.shape[0] == 4 and data0.addressable_shards[0].data.shape[0] == 1
  for leaf in jax.tree.leaves((ts.agent, ts.obs_stats, ts.rng, ts.recent_returns, ts.iteration)):
    assert leaf.sharding.is_fully_replicated and set(leaf.sharding.device_set) == devs, leaf.sharding
  assert trainer.num_traces == 1 + 1, trainer.num_traces  # plain + sharded; no retrace

  # the compiled program: gradients all-reduced, the minibatch never all-gathered whole
  hlo = trainer.iteration.lower(ts).compile().as_text()
  coll = _collectives(hlo)
  assert coll["all-reduce"] > 0, coll
  # all-gathers only of per-robot scalars (the finished-episode mask/returns for the recent
  # ring): nothing of the buffer or the [G, B] minibatch
  for shape in re.findall(r"= \(?(\w+\[[\d,]*\])[^=]* all-gather(?:-start)?\(", hlo):
    n = int(np.prod([int(v) for v in re.findall(r"\d+", shape.split("[")[1])] or [1]))
    assert n <= 2 * tc.num_envs, f"unexpected all-gather of {shape}"
  facts = {"seconds_per_iteration": secs, "state_leaves": n_state, "metric_leaves": n_metrics, "collectives": coll,
           "devices": [str(d) for d in mesh.devices.flat]}
  print(json.dumps(facts))
  print("OK")
  return 0


def _compare(what, a, b) -> int:
  la, ta = jax.tree.flatten(a)
  lb, tb = jax.tree.flatten(b)
  assert ta == tb, f"{what}: tree structures differ"
  paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(a)[0]]
  bad = []
  for p, x, y in zip(paths, la, lb):
    x, y = np.asarray(x), np.asarray(y)
    if x.shape != y.shape or x.dtype != y.dtype:
      bad.append(f"{p}: {x.shape}/{x.dtype} vs {y.shape}/{y.dtype}")
    elif np.issubdtype(x.dtype, np.inexact):
      if not np.allclose(x, y, atol=ATOL, rtol=RTOL, equal_nan=True):
        bad.append(f"{p}: max |diff| {np.nanmax(np.abs(x - y)):.3g}")
    elif not np.array_equal(x, y):
      bad.append(f"{p}: {np.sum(x != y)} of {x.size} entries differ")
  assert not bad, f"{what}: sharded != unsharded at\n  " + "\n  ".join(bad)
  return len(la)


if __name__ == "__main__":
  sys.exit(main())
