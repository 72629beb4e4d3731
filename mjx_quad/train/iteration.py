"""The training iteration's two parts, as pure functions of a `training.Trainer`'s static pieces
(its configs, env, networks, shards) and a TrainState:

    collect: TrainState -> TrainState, step metrics     K env steps of every robot
    learn:   TrainState -> TrainState, update metrics   G TD3 updates, the counters

`Trainer` jits `run_parts(collect, learn)` as one iteration, or (TrainConfig.split_iteration)
each part on its own. Nothing here syncs with the host.

collect: lax.scan over K control steps: actor(normalised obs) + exploration noise (uniform random
actions during warm-up) -> vmapped env.step with auto-reset -> Transition(obs, action, reward,
final_obs, terminated, truncated) inserted into the device ring buffer; noise reset for finished
robots; running observation statistics updated.
learn: lax.scan over G TD3 updates on minibatches sampled as one [G, B] block, observations
normalised with the current statistics (no update until every ring holds a minibatch); a block of
updates that gives a non-finite loss or parameter is dropped for the last finite agent (guard.py).
"""
from __future__ import annotations

from typing import Callable, Dict, Tuple

import jax
import jax.numpy as jnp

from mjx_quad.agent import hparams, normalizer, replay
from mjx_quad.agent import noise as noise_lib
from mjx_quad.agent import td3
from mjx_quad.train import guard as guard_lib
from mjx_quad.train.state import RECENT, TrainState, push_recent

Metrics = Dict[str, jax.Array]


def env_step(t, ts: TrainState, k: jax.Array) -> Tuple[TrainState, Metrics]:
  """Control step k of the iteration for every robot of trainer `t`: act, step, store."""
  tc, cfg = t.train_config, t.td3_config
  rng, k_noise, k_rand, k_reset = jax.random.split(ts.rng, 4)
  obs = ts.env_state.obs
  noise_state, eps = noise_lib.sample(ts.noise, k_noise, cfg, ts.hp)
  action = jnp.clip(t.policy(ts.agent.actor_params, ts.obs_stats, obs) + eps, -1.0, 1.0)
  env_steps_so_far = (ts.iteration * tc.env_steps_per_iter + k) * tc.num_envs
  warm = env_steps_so_far < tc.warmup_steps
  action = jnp.where(warm, jax.random.uniform(k_rand, action.shape, minval=-1.0, maxval=1.0), action)
  nxt = jax.vmap(t.env.step)(ts.env_state, action)
  done = nxt.done > 0
  trunc = nxt.info["truncation"]
  # the learner's fall penalty, reward weights and kernel widths replace the env config's (equal
  # unless a population varies them; each acts on its own term, where the reward variant has it)
  reward = hparams.learner_reward(nxt.reward, nxt.metrics, ts.hp, t.config_hp,
                                  t.env_config.reward_weights[3])
  trans = replay.Transition(obs=obs, action=action, reward=reward,
                            next_obs=nxt.info["final_obs"], terminated=nxt.done * (1.0 - trunc),
                            truncated=trunc)
  # returns as this learner is paid them (the env's own episode return is the config's reward)
  ep_return = ts.learner_return + reward
  ring, pos, count = push_recent(ts.recent_returns, ts.recent_pos, ts.recent_count, ep_return, done)
  obs_stats = normalizer.update(ts.obs_stats, obs) if tc.normalize_obs else ts.obs_stats
  # robots [N] -> [S, N/S]: shard s owns robots s*N/S ... (s+1)*N/S - 1 and ring s
  trans = jax.tree.map(lambda x: x.reshape((t.num_shards, -1) + x.shape[1:]), trans)
  ts = ts.replace(
      buffer=jax.vmap(replay.insert)(ts.buffer, trans), env_state=nxt,
      noise=noise_lib.reset(noise_state, done, k_reset, cfg, ts.hp), obs_stats=obs_stats, rng=rng,
      episodes=ts.episodes + jnp.sum(done).astype(jnp.int32),
      falls=ts.falls + jnp.sum(nxt.metrics["fell"]).astype(jnp.int32),
      nonfinite=ts.nonfinite + jnp.sum(nxt.metrics["nonfinite"]).astype(jnp.int32),
      learner_return=jnp.where(done, 0.0, ep_return),
      recent_returns=ring, recent_pos=pos, recent_count=count)
  step_metrics = {f"reward/{k}": jnp.mean(v) for k, v in nxt.metrics.items()
                  if k not in ("fell", "nonfinite")}
  step_metrics["reward/total"] = jnp.mean(nxt.reward)
  step_metrics["fall_rate"] = jnp.mean(nxt.metrics["fell"])
  step_metrics["speed"] = jnp.mean(nxt.pipeline_state.qvel[:, 0])
  return ts, step_metrics


def collect(t, ts: TrainState) -> Tuple[TrainState, Metrics]:
  """The iteration's K env steps of all robots (their metrics averaged over the steps)."""
  ts, step_m = jax.lax.scan(lambda s, k: env_step(t, s, k), ts,
                            jnp.arange(t.train_config.env_steps_per_iter))
  return ts, jax.tree.map(jnp.mean, step_m)


def sample(t, buffer: replay.ReplayBuffer, hp: hparams.HParams, key: jax.Array) -> replay.Transition:
  """One iteration's G minibatches [G, B, ...] from the S shards' rings (B/S from each); with
  `n_step` > 1 as n-step returns under the learner's own gamma."""
  tc = t.train_config
  S, G = t.num_shards, tc.updates_per_iter
  n, shape = t.td3_config.n_step, (G, tc.batch_size // S)
  if n == 1:
    draw = lambda b, k: replay.sample(b, k, shape)
  else:  # a shard's ring gets its num_envs / S robots' rows in each insert
    draw = lambda b, k: replay.sample_nstep(b, k, shape, n, tc.num_envs // S, hp.gamma)
  per_shard = jax.vmap(draw)(buffer, jax.random.split(key, S))   # [S, G, B/S, ...]
  return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1).reshape((G, tc.batch_size) + x.shape[3:]),
                      per_shard)


def updates(t, ts: TrainState) -> Tuple[TrainState, Metrics]:
  """G TD3 updates on minibatches drawn as one [G, B] block (observations normalised)."""
  rng, k_sample, k_upd = jax.random.split(ts.rng, 3)
  batches = sample(t, ts.buffer, ts.hp, k_sample)                # [G, B, ...]
  if t.batch_sharding is not None:
    batches = jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, t.batch_sharding), batches)
  batches = batches.replace(obs=t.normalize(ts.obs_stats, batches.obs),
                            next_obs=t.normalize(ts.obs_stats, batches.next_obs))
  agent, m = td3.updates_scan(ts.agent, batches, k_upd, t.nets, t.td3_config, ts.hp)
  return ts.replace(agent=agent, rng=rng), m


def learn(t, ts: TrainState) -> Tuple[TrainState, Metrics]:
  """The iteration's G updates (once the rings hold a minibatch) and its counters."""
  tc = t.train_config

  def skip(ts):
    zeros = jax.eval_shape(lambda s: updates(t, s)[1], ts)
    return ts, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), zeros)

  ready = jnp.min(ts.buffer.size) >= tc.batch_size // t.num_shards
  ts, upd_m = jax.lax.cond(ready, lambda s: updates(t, s), skip, ts)
  # the divergence guard: non-finite losses or parameters -> the last finite agent (guard.py)
  agent, guard, guard_m = guard_lib.check(ts.guard, ts.agent, upd_m)
  ts = ts.replace(agent=agent, guard=guard)
  metrics = {f"td3/{k}": v for k, v in upd_m.items()}
  metrics.update(guard_m)
  ts = ts.replace(iteration=ts.iteration + 1)
  metrics["recent_return"] = jnp.where(
      ts.recent_count > 0,
      jnp.sum(jnp.where(jnp.arange(RECENT) < ts.recent_count, ts.recent_returns, 0.0))
      / jnp.maximum(ts.recent_count, 1), jnp.nan)
  metrics["episodes"] = ts.episodes
  metrics["falls"] = ts.falls
  metrics["nonfinite"] = ts.nonfinite
  metrics["buffer_size"] = jnp.sum(ts.buffer.size)
  return ts, metrics


def run_parts(collect: Callable, learn: Callable, ts: TrainState) -> Tuple[TrainState, Metrics]:
  """One iteration from its two parts: collect's step metrics and learn's, in the key order a jit's
  output dict has (sorted), whichever way it ran."""
  ts, metrics = collect(ts)
  ts, learned = learn(ts)
  return ts, dict(sorted({**metrics, **learned}.items()))
