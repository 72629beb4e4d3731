"""A learner's training state and the pure functions on it outside the jitted iteration.

    TrainState          every leaf one learner carries from iteration to iteration (its divergence
                        guard's last finite agent too: mjx_quad/train/guard.py)
    push_recent         the ring of the last RECENT finished episodes' returns (the return stop rule)
    checkpoint_tree     what a checkpoint holds of a TrainState, and `from_checkpoint_tree` back
    step_budget, target_return   a run's budget and its return stop rule's threshold

`mjx_quad/train/trainer.py` builds the jitted `init` and `iteration` that make and advance it.
"""
from __future__ import annotations

from typing import Any, Dict, NamedTuple, Tuple

import flax.struct
import jax
import jax.numpy as jnp

from mjx_quad.agent import hparams, normalizer, replay
from mjx_quad.agent import noise as noise_lib
from mjx_quad.agent import td3
from mjx_quad.config import EnvConfig, TrainConfig
from mjx_quad.train import guard as guard_lib
from mjx_quad.sim.rewards import DEFAULT_TARGET_RETURN

RECENT = 100  # the stop rule's window: last 100 finished episodes


class Member(NamedTuple):
  """One learner of a population: its seed and its hyperparameter overrides (hparams names)."""
  seed: int
  overrides: Tuple[Tuple[str, float], ...] = ()


@flax.struct.dataclass
class TrainState:
  agent: td3.TD3State
  hp: hparams.HParams       # this learner's scalar hyperparameters
  buffer: replay.ReplayBuffer  # leaves [S, capacity/S, ...]: one ring per shard (device)
  env_state: Any            # brax State, batched over robots
  noise: noise_lib.NoiseState
  obs_stats: normalizer.RunningStats
  rng: jax.Array
  iteration: jax.Array      # int32: iterations done
  episodes: jax.Array       # int32: finished episodes, all robots
  falls: jax.Array          # int32: of which ended by a fall
  nonfinite: jax.Array      # int32: robots reset after non-finite physics
  learner_return: jax.Array # [N] running episode return of each robot, under this learner's reward
  recent_returns: jax.Array # [RECENT] returns of the last finished episodes (ring)
  recent_pos: jax.Array     # int32 ring write position
  recent_count: jax.Array   # int32 entries written (saturates at RECENT)
  guard: guard_lib.GuardState  # the divergence guard: the last finite agent, restore counts (guard.py)


def push_recent(ring, pos, count, values, mask):
  """Writes values[mask] into the ring (keeping the last RECENT of them)."""
  mask = mask.astype(jnp.int32)
  n = jnp.sum(mask)
  rank = jnp.cumsum(mask) - 1
  skip = jnp.maximum(n - RECENT, 0)
  keep = (mask > 0) & (rank >= skip)
  idx = jnp.where(keep, (pos + rank - skip) % RECENT, RECENT)  # RECENT = out of bounds: dropped
  ring = ring.at[idx].set(values, mode="drop")
  wrote = jnp.minimum(n, RECENT)
  return ring, (pos + wrote) % RECENT, jnp.minimum(count + wrote, RECENT)


def step_budget(train: TrainConfig, env: EnvConfig) -> int:
  """Env steps over all robots (per learner): --total-steps, else the seed's --max-episodes x 400;
  0 = no step budget."""
  return train.total_steps if train.total_steps > 0 else train.max_episodes * env.episode_steps


def target_return(train: TrainConfig, env: EnvConfig) -> float:
  return train.target_return if train.target_return is not None else DEFAULT_TARGET_RETURN[env.reward]


def checkpoint_tree(ts: TrainState, save_buffer: bool) -> Dict[str, Any]:
  """What a checkpoint holds. Env states, noise and running returns are re-drawn on resume."""
  tree = {"agent": ts.agent, "hp": ts.hp, "obs_stats": ts.obs_stats, "rng": ts.rng,
          "counters": {"iteration": ts.iteration, "episodes": ts.episodes, "falls": ts.falls,
                       "nonfinite": ts.nonfinite, "recent_returns": ts.recent_returns,
                       "recent_pos": ts.recent_pos, "recent_count": ts.recent_count}}
  if save_buffer:
    tree["buffer"] = ts.buffer
  return tree


def from_checkpoint_tree(ts: TrainState, tree: Dict[str, Any]) -> TrainState:
  """`ts` with what `tree` (a restored `checkpoint_tree`) holds; a tree without "hp" (a checkpoint
  from before the hyperparameters were state) or without "buffer" keeps `ts`'s."""
  c = tree["counters"]
  ts = ts.replace(agent=tree["agent"], hp=tree.get("hp", ts.hp), obs_stats=tree["obs_stats"], rng=tree["rng"],
                  iteration=c["iteration"], episodes=c["episodes"], falls=c["falls"],
                  nonfinite=c["nonfinite"], recent_returns=c["recent_returns"],
                  recent_pos=c["recent_pos"], recent_count=c["recent_count"])
  if "buffer" in tree:
    ts = ts.replace(buffer=tree["buffer"])
  return ts
