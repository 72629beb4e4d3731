"""The rows that take one training iteration apart: memory (its bytes) and profile (its seconds).

Same conventions as benchmarks/rows.py (flat dicts, `benchmarks/run.py` prints and saves them;
K = `TrainConfig.env_steps_per_iter` control steps of all N robots per timed call):

  memory    training state size (eval_shape, exact) and, where the backend reports it,
            device memory after a few iterations.
  profile   pieces of one iteration timed alone (physics, env step, actor forward, noise,
            buffer insert, update scan).
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Optional

import jax
import jax.numpy as jnp

from benchmarks import timing
from benchmarks.rows import Options, tree_mib, ceiling, env, rollout, training
from mjx_quad.train import iteration as collect_learn
from mjx_quad.agent import normalizer, replay
from mjx_quad.agent import noise as noise_lib
from mjx_quad.config import TD3Config
from mjx_quad.train.trainer import Trainer


def _insert(buf, trans):
  """`replay.insert` into the Trainer's buffer: [S] rings, robots split evenly between them."""
  if jnp.ndim(buf.size) == 0:
    return replay.insert(buf, trans)
  s = buf.size.shape[0]
  trans = jax.tree.map(lambda x: x.reshape((s, -1) + x.shape[1:]), trans)
  return jax.vmap(replay.insert)(buf, trans)


# ----- memory at a given size (default: 2048 robots, 1M-transition buffer) ----------
def memory(n: int, buffer_size: int, opts: Options, execute: bool) -> Dict[str, Any]:
  """State size from shapes (no allocation); with execute, also run 2 iterations for the
  device's memory figures and the executable's own memory analysis."""
  tc = opts.train_config(n, buffer_size=buffer_size)
  trainer = Trainer(opts.env_config(), TD3Config(), tc)
  shapes = jax.eval_shape(trainer.init, jax.random.PRNGKey(opts.seed))
  out = {"row": "memory", "num_envs": n, "buffer_size": buffer_size, "batch_size": tc.batch_size,
         "state_mib": tree_mib(shapes), "buffer_mib": trainer.buffer_bytes() / 2**20,
         "executed": bool(execute)}
  if execute:
    ts = trainer.init(jax.random.PRNGKey(opts.seed))
    compiled, compile_s = timing.compile_aot(trainer.iteration, ts)
    for _ in range(max(2, math.ceil(tc.batch_size / (n * tc.env_steps_per_iter)) + 1)):
      ts, metrics = compiled(ts)
    jax.block_until_ready(ts)
    out.update(compile_s=compile_s, **{f"exe_{k}": v for k, v in timing.executable_memory(compiled).items()},
               **{f"device_{k}": v for k, v in timing.device_memory().items()})
    del ts
  return out


# ----- profile: the pieces of one iteration, each alone -----------------------------
def profile(n: int, opts: Options, known: Optional[Dict[str, Dict[str, Any]]] = None) -> List[Dict[str, Any]]:
  """Seconds per ITERATION of each piece (K env steps / G updates), each compiled alone.

  `known` may hold already-measured rows for this n ("ceiling", "env", "rollout", "training"),
  so they are not compiled twice.
  """
  known = dict(known or {})
  k = opts.env_steps_per_iter
  for name, fn in (("ceiling", ceiling), ("env", env), ("rollout", rollout), ("training", training)):
    if name not in known:
      known[name] = fn(n, opts)
  trainer = Trainer(opts.env_config(), TD3Config(), opts.train_config(n))
  ts = trainer.init(jax.random.PRNGKey(opts.seed))
  obs = ts.env_state.obs
  rows = []

  def piece(name, what, m: timing.Measurement):
    rows.append({"row": "profile", "piece": name, "what": what, "num_envs": n,
                 "iter_s": m.call_s, **m.summary()})

  # actor forward on normalised observations, K times (carry-dependent, not hoisted)
  def actor_chunk(carry):
    o, params, stats = carry
    def body(o, _):
      a = trainer.policy(params, stats, o)
      return o + 1e-7 * jnp.mean(a), None
    o = jax.lax.scan(body, o, None, length=k)[0]
    return o, params, stats
  piece("actor_forward", f"actor MLP {tuple(trainer.td3_config.actor_hidden)} on [N, obs] x K",
        timing.measure(jax.jit(actor_chunk), (obs, ts.agent.actor_params, ts.obs_stats),
                       repeats=opts.repeats, min_repeat_s=opts.min_repeat_s))

  def noise_chunk(carry):
    ns, key = carry
    def body(c, _):
      ns, key = c
      key, kn = jax.random.split(key)
      ns, _ = noise_lib.sample(ns, kn, trainer.td3_config)
      return (ns, key), None
    return jax.lax.scan(body, (ns, key), None, length=k)[0]
  piece("noise", f"{trainer.td3_config.exploration} exploration noise x K",
        timing.measure(jax.jit(noise_chunk), (ts.noise, jax.random.PRNGKey(2)),
                       repeats=opts.repeats, min_repeat_s=opts.min_repeat_s))

  ex = trainer._example_transition()
  batch = jax.tree.map(lambda x: jnp.ones((n,) + x.shape, x.dtype), ex)

  def insert_chunk(carry):
    buf, stats, batch = carry
    def body(c, _):
      buf, stats = c
      return (_insert(buf, batch), normalizer.update(stats, batch.obs)), None
    buf, stats = jax.lax.scan(body, (buf, stats), None, length=k)[0]
    return buf, stats, batch
  piece("buffer_insert", f"ring insert of N transitions (+ obs stats) x K into {opts.buffer_size:,d}",
        timing.measure(jax.jit(insert_chunk, donate_argnums=0),  # donated copy: in place, as in training
                       jax.tree.map(jnp.copy, (ts.buffer, ts.obs_stats)) + (batch,),
                       repeats=opts.repeats, min_repeat_s=opts.min_repeat_s))

  # updates: G TD3 updates on minibatches sampled from a (filled) buffer
  ts = ts.replace(buffer=ts.buffer.replace(
      size=jnp.full_like(ts.buffer.size, ts.buffer.capacity)))
  upd = jax.jit(lambda ts: collect_learn.updates(trainer, ts)[0], donate_argnums=0)
  piece("update_scan", f"sample [G={opts.updates_per_iter}, B={opts.batch_size}] + G TD3 updates",
        timing.measure(upd, ts, repeats=opts.repeats, min_repeat_s=opts.min_repeat_s))

  iter_s = {name: known[name]["call_s"] for name in known}
  rows.insert(0, {"row": "profile", "piece": "physics", "what": "raw mjx.step x substeps x K (ceiling)",
                  "num_envs": n, "iter_s": iter_s["ceiling"], "compile_s": known["ceiling"]["compile_s"]})
  rows.insert(1, {"row": "profile", "piece": "env_step", "what": "AutoReset env.step x K (env row)",
                  "num_envs": n, "iter_s": iter_s["env"], "compile_s": known["env"]["compile_s"]})
  rows.append({"row": "profile", "piece": "rollout", "what": "env + actor + noise + insert x K (rollout row)",
               "num_envs": n, "iter_s": iter_s["rollout"], "compile_s": known["rollout"]["compile_s"]})
  rows.append({"row": "profile", "piece": "iteration", "what": "rollout + G updates (training row)",
               "num_envs": n, "iter_s": iter_s["training"], "compile_s": known["training"]["compile_s"]})
  total = iter_s["training"]
  for r in rows:
    r.setdefault("call_s", r["iter_s"])
    r["share_of_iteration"] = r["iter_s"] / total
  return rows
