"""AutoReset: the env wrapper that resets finished robots inside `step` (one robot; vmap it).

A finished robot (fallen, non-finite or at the time limit) is replaced by a fresh one in the same
`step`, with a fresh fault drawn unless kept, while `info` carries what a learner needs across the
boundary: the true last observation for bootstrapping and the finished episode's return/length.
"""
from __future__ import annotations

import dataclasses
from typing import Optional

import jax
import jax.numpy as jnp

from mjx_quad.sim.env import QuadrupedEnv, State, mjx  # env imports MJX quietly, before brax
from brax.envs import base as brax_base

from mjx_quad.sim import faults


class AutoReset(brax_base.Wrapper):
  """Resets finished robots inside `step`, keeping what a learner needs.

  Works on ONE robot (vmap it). After `step`:
    info['final_obs']       the true last observation of the step (before any reset),
                            for bootstrapping through a time-limit truncation;
    info['episode_return'], info['episode_length']   of the running episode;
    info['done_return'], info['done_length']         of the episode that just ended
                                                     (valid where done = 1).
  `reward`, `done`, `metrics`, `info['truncation']` are those of the real step.
  keep_fault=True keeps each robot's fault across resets (for fault overrides);
  otherwise a fresh fault is drawn from the env's spec at every reset.
  mix=True (a 'random' spec): each robot carries info['fault_weights'] ([NUM_CONDITIONS], the
  condition weights of `faults.sample`) and info['onset_scale'] across its resets, and draws
  every fresh fault with them; the trainer sets them between iterations (`fault_mix.py`:
  balanced sampling and the curriculum). They start at the sampler's own law.
  """

  def __init__(self, env: QuadrupedEnv, keep_fault: bool = False, mix: bool = False):
    super().__init__(env)
    self.keep_fault = keep_fault
    self.mix = mix
    self._prior = faults.prior_weights(env.config.fault_sampler) if mix else None

  def reset(self, rng: jax.Array, fault: Optional[faults.FaultState] = None,
            weights: Optional[jax.Array] = None, onset_scale: Optional[jax.Array] = None) -> State:
    if self.mix:
      weights = jnp.asarray(self._prior) if weights is None else weights
      onset_scale = jnp.ones(()) if onset_scale is None else onset_scale
      state = self.env.reset(rng, fault, weights, onset_scale)
    else:
      state = self.env.reset(rng, fault)
    zero = jnp.zeros(())
    state.info.update(final_obs=state.obs, episode_return=zero, episode_length=zero,
                      done_return=zero, done_length=zero)
    if self.mix:
      state.info.update(fault_weights=weights, onset_scale=onset_scale)
    return state

  def step(self, state: State, action: jax.Array) -> State:
    nxt = self.env.step(state, action)
    ep_ret = state.info["episode_return"] + nxt.reward
    ep_len = state.info["episode_length"] + 1.0
    rng, k_reset = jax.random.split(state.info["rng"])
    mix = {k: state.info[k] for k in ("fault_weights", "onset_scale")} if self.mix else {}
    fresh = self.reset(k_reset, state.info["fault"] if self.keep_fault else None,
                       mix.get("fault_weights"), mix.get("onset_scale"))
    done = nxt.done > 0
    sel = lambda a, b: jax.tree.map(lambda x, y: jnp.where(done, x, y), a, b)
    info = dict(nxt.info, rng=rng)
    keep = {k: info[k] for k in ("rng", "truncation")}
    info = sel({k: fresh.info[k] for k in info}, info)
    info.update(keep)
    info.update(final_obs=nxt.obs,
                episode_return=jnp.where(done, 0.0, ep_ret),
                episode_length=jnp.where(done, 0.0, ep_len),
                done_return=jnp.where(done, ep_ret, 0.0),
                done_length=jnp.where(done, ep_len, 0.0))
    return nxt.replace(pipeline_state=select_data(done, fresh.pipeline_state, nxt.pipeline_state,
                                                  self.env.config.impl),
                       obs=jnp.where(done, fresh.obs, nxt.obs), info=info)


def select_data(done: jax.Array, fresh: mjx.Data, data: mjx.Data, impl: str = "jax") -> mjx.Data:
  """`fresh` where done, else `data`. On MuJoCo Warp the implementation's own buffers
  (`Data._impl`: contacts, constraint rows; device buffers that warp's kernels address) stay as
  they are: the next step recomputes them from the selected fields (selecting them leaks a
  tracer out of the warp call)."""
  where = lambda a, b: jax.tree.map(lambda x, y: jnp.where(done, x, y), a, b)
  if impl != "warp":
    return where(fresh, data)
  names = [f.name for f in dataclasses.fields(data) if f.name != "_impl"]
  return data.replace(**{n: where(getattr(fresh, n), getattr(data, n)) for n in names})
