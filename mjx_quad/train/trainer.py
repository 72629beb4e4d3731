"""The jitted training iteration: K env steps of all robots, then G TD3 updates.

    TrainState --iteration--> TrainState, metrics       (one jax.jit, state donated)

One iteration is (1.) `collect`, K control steps of every robot into the device ring buffer, then
(2.) `learn`, G TD3 updates: mjx_quad/train/iteration.py. With TrainConfig.split_iteration the two
are donated jits of their own, which `Trainer.compile_iteration` compiles side by side.
The state itself and its checkpoint tree are mjx_quad/train/state.py. The Python
loop outside (mjx_quad/train/runner.py) only logs, evaluates, checkpoints and tests the
stop rule; nothing here syncs with the host.

Populations: `Trainer(..., members=[Member(seed, overrides), ...])` with P > 1
members vmaps `init`, `iteration` and `evaluate` over a leading member axis of
every TrainState leaf: P independent learners (their own parameters, optimiser
states, replay rings, robots, noise and `hparams.HParams`) in one jit. Member i
computes what a single run with its seed and hyperparameters computes.
"""
from __future__ import annotations

import functools
from typing import Any, Callable, Dict, Optional, Sequence, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad import xla_options
from mjx_quad.train import background, iteration as collect_learn, fault_mix, guard as guard_lib, state as train_state
from mjx_quad.sim import faults
from mjx_quad.evaluate import gait as gait_eval
from mjx_quad.agent import hparams, normalizer, replay
from mjx_quad.agent import noise as noise_lib
from mjx_quad.agent import td3
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.sim.auto_reset import AutoReset
from mjx_quad.sim.env import QuadrupedEnv
from mjx_quad.train.state import (RECENT, Member, TrainState, step_budget,  # noqa: F401
                                  target_return)


class Trainer:
  """Builds the jitted `init` and `iteration` for one (env, TD3, train) configuration."""

  # Optional sharding of the [G, B, ...] minibatch (set by distributed.shard): keeps each
  # update's batch split along B, on the devices whose rings it was drawn from.
  batch_sharding = None

  def __init__(self, env_config: EnvConfig, td3_config: TD3Config, train_config: TrainConfig,
               num_shards: int = 1, members: Optional[Sequence[Member]] = None):
    """num_shards: replay rings (one per device when sharded; robots, buffer capacity and the
    minibatch are split evenly between them, each robot writing only into its own shard's ring).
    members: the learners of a population (None = one learner, seed train_config.seed, the
    configs' hyperparameters; its state has no member axis)."""
    for name, v in (("num_envs", train_config.num_envs), ("buffer_size", train_config.buffer_size),
                    ("batch_size", train_config.batch_size)):
      if v % num_shards:
        raise ValueError(f"{name} {v} must be divisible by the number of devices {num_shards}")
    self.num_shards = num_shards
    self.env_config = env_config
    self.td3_config = td3_config
    self.train_config = train_config
    if env_config.impl == "warp":  # warp counts every world of nested vmaps (learners x robots)
      biggest = max(len(members or ()), 1) * max(
          train_config.num_envs, len(gait_eval.cases_for(env_config)) * train_config.eval_episodes)
      if biggest > env_config.warp_worlds:
        raise ValueError(f"impl 'warp': a batch of {biggest} robots exceeds EnvConfig.warp_worlds "
                         f"{env_config.warp_worlds} (--warp-worlds)")
    self.base_env = QuadrupedEnv(env_config)
    self.mixing = train_config.fault_balance > 0 or train_config.curriculum
    if self.mixing and env_config.fault.strip() != "random":
      raise ValueError(f"--fault-balance / --curriculum steer a 'random' fault run; the fault is "
                       f"{env_config.fault!r}")
    if self.mixing and env_config.fault_sampler.healthy_prob >= 1.0:
      raise ValueError("--fault-balance / --curriculum need faulty robots: --random-healthy-prob is 1")
    self.env = AutoReset(self.base_env, mix=self.mixing)
    self.obs_size = self.base_env.observation_size
    self.action_size = self.base_env.action_size
    actor_in = self.base_env.actor_observation_size  # < obs_size with an asymmetric critic
    self.nets = td3.make_networks(self.action_size, td3_config,
                                  actor_in if actor_in != self.obs_size else None)
    self.members = tuple(members) if members else (Member(train_config.seed),)
    self.population = len(self.members) if members else 0  # 0: one learner, no member axis
    if self.population and num_shards > 1:
      raise ValueError("a population runs on one device: use --devices 1 with --population/--sweep")
    hps = [hparams.make(env_config, td3_config, dict(m.overrides)) for m in self.members]
    self.hp = hps[0]  # the single learner's (population: member 0's)
    self.member_hp = hparams.stack(hps)
    self.config_hp = hparams.defaults(env_config, td3_config)  # Python floats: what the env pays
    self.gait = gait_eval.GaitEval(self.base_env, gait_eval.cases_for(env_config),
                                   train_config.eval_episodes)
    if self.mixing and tuple(self.gait.cases[:faults.NUM_CONDITIONS]) != faults.condition_names():
      raise AssertionError("the fault mix reads the gait eval's first cases as faults.condition_names()")
    # XLA compile options of these jits alone (TrainConfig.xla_options; None: XLA's defaults)
    self.compiler_options = xla_options.jit_options(train_config.xla_options)
    jit = functools.partial(jax.jit, compiler_options=self.compiler_options)
    # the policy `init` will hold, without its env reset and replay ring (the peers' step-0 eval
    # starts on it while `init` compiles); one learner
    self.initial_policy = jit(self._initial_policy)
    members_of = jax.vmap if self.population else (lambda f: f)  # a population: over its member axis
    self.init = jit(members_of(self._init))
    self.evaluate = jit(jax.vmap(self._evaluate, in_axes=(0, 0, None)) if self.population else self._evaluate)
    if train_config.split_iteration:  # the same iteration as two jits (`compile_iteration`)
      if num_shards > 1:
        raise ValueError(f"split_iteration runs on one device, not {num_shards} (--devices 1)")
      self.collect = jit(members_of(self._traced_collect), donate_argnums=0)
      self.learn = jit(members_of(self._learn), donate_argnums=0)
      self.iteration = self._split_iteration
    else:
      self.iteration = jit(members_of(self._iteration), donate_argnums=0)
    self.num_traces = 0  # incremented when `iteration` is traced (recompile detector)
    self._evaluate_compiled = None  # compile_evaluation's executable, once it has run

  def compile_iteration(self, shapes) -> Callable:
    """The iteration compiled ahead for states of `shapes` (`state_shapes()`, or a state): the
    one jit's executable, or with split_iteration `collect`'s and `learn`'s, compiled side by side
    in two threads (XLA compiles outside the GIL) and called one after the other."""
    if not self.train_config.split_iteration:
      return self.iteration.lower(shapes).compile()
    learn = background.Background(lambda s: self.learn.lower(s).compile(), shapes)  # learn takes
    try:                                                    # what collect returns: the same shapes
      collect = self.collect.lower(shapes).compile()
    finally:  # an error or Ctrl-C here leaves no compile running behind it
      learn.join()
    return functools.partial(collect_learn.run_parts, collect, learn.wait())

  def _init_args(self) -> tuple:  # one learner: PRNGKey(seed); a population: each member's, and its hp
    if not self.population:
      return (jax.random.PRNGKey(self.train_config.seed),)
    return jnp.stack([jax.random.PRNGKey(m.seed) for m in self.members]), self.member_hp

  def state_shapes(self):
    """`initial_state()`'s shapes and dtypes (jax.ShapeDtypeStruct; its fault mix keeps init's),
    without running init: what the iteration can compile for while init runs (runner.py)."""
    return jax.eval_shape(self.init, *self._init_args())

  def initial_state(self) -> "TrainState":
    """The run's first state: one learner from PRNGKey(seed), or every member from its own."""
    ts = self.init(*self._init_args())
    if self.mixing:  # the first faults follow the sampler's law; the mix applies from each reset on
      tc = self.train_config
      w, scale = fault_mix.initial(self.env_config.fault_sampler, tc.fault_balance, tc.curriculum)
      P = max(self.population, 1)
      ts = self.set_fault_mix(ts, np.tile(w, (P, 1)), np.full(P, scale, np.float32))
    return ts

  def fault_mix_of(self, ts: "TrainState") -> Tuple[np.ndarray, np.ndarray]:
    """(weights [P, C], onset_scale [P]) of each learner (robot 0's; all its robots share them)."""
    info = ts.env_state.info  # robot 0 of each learner, indexed on the device
    w = np.asarray(jax.device_get(info["fault_weights"][..., 0, :]))
    s = np.asarray(jax.device_get(info["onset_scale"][..., 0]))
    return (w[None], s[None]) if not self.population else (w, s)

  def set_fault_mix(self, ts: "TrainState", weights: np.ndarray, onset_scale: np.ndarray) -> "TrainState":
    """Every robot of learner p draws its next faults with weights[p] and onset_scale[p]."""
    info = dict(ts.env_state.info)
    w = np.asarray(weights, np.float32)
    s = np.asarray(onset_scale, np.float32)
    if not self.population:
      w, s = w[0], s[0]
    N = self.train_config.num_envs
    new_w = np.broadcast_to(w[..., None, :], w.shape[:-1] + (N, w.shape[-1]))
    new_s = np.broadcast_to(s[..., None], s.shape + (N,))
    for k, v in (("fault_weights", new_w), ("onset_scale", new_s)):
      old = info[k]  # uncommitted stays uncommitted: a committed leaf would compile the iteration again
      new = jnp.asarray(v, old.dtype)
      info[k] = jax.device_put(new, old.sharding) if getattr(old, "committed", False) else new
    return ts.replace(env_state=ts.env_state.replace(info=info))

  def member(self, ts: "TrainState", i: int) -> "TrainState":
    """Learner i's state (the state itself for a single learner)."""
    return jax.tree.map(lambda x: x[i], ts) if self.population else ts

  def run_evaluation(self, ts: "TrainState", online: bool = False, starts: int = 0) -> Dict[str, jax.Array]:
    """The gait eval of every learner's deterministic policy ([C] leaves, or [P, C]): the policy
    it exports (`td3.policy_params`), or with `online` the online actor; on `eval_inputs(starts)`."""
    params = ts.agent.actor_params if online else td3.policy_params(ts.agent)  # the same tree
    return (self._evaluate_compiled or self.evaluate)(params, ts.obs_stats, self.eval_inputs(starts))

  def eval_inputs(self, starts: int = 0) -> gait_eval.Inputs:
    """The gait eval's inputs. starts 0: its fixed starts (gait_eval.EVAL_SEED, the same at every
    eval, so successive evals compare); else fresh ones from that key folded with `starts` (the
    runner's iteration count: a confirming eval, `stopping.GaitStop.confirm_next`, independent of
    the eval it confirms). The same cases and shapes: the eval does not compile again."""
    base = self.gait.inputs
    if not starts:
      return base
    keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(gait_eval.EVAL_SEED), starts), self.gait.episodes)
    return base._replace(keys=jnp.tile(keys, (len(self.gait.cases), 1)))

  def evaluation_spec(self, ts: "TrainState"):
    """Shapes, dtypes and shardings of the gait eval's state arguments: all `compile_evaluation`
    needs, taken before `iteration` donates `ts`."""
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding,
                                                       weak_type=getattr(x, "weak_type", False)),
                        (td3.policy_params(ts.agent), ts.obs_stats))

  def compile_evaluation(self, spec) -> None:
    """Compiles the gait eval for `spec` ahead of its first call; `run_evaluation` then runs that
    executable. It reads no state, so the runner calls it in a thread while the first iteration
    compiles (on a GPU the eval's compile was 15 of the 18 s of the first eval)."""
    self._evaluate_compiled = self.evaluate.lower(*spec, self.gait.inputs).compile()

  # ----- state ----------------------------------------------------------------
  def _example_transition(self) -> replay.Transition:
    o = jnp.zeros((self.obs_size,), jnp.float32)
    a = jnp.zeros((self.action_size,), jnp.float32)
    s = jnp.zeros((), jnp.float32)
    return replay.Transition(obs=o, action=a, reward=s, next_obs=o, terminated=s, truncated=s)

  def _init(self, key: jax.Array, hp: Optional[hparams.HParams] = None) -> TrainState:
    tc = self.train_config
    hp = self.hp if hp is None else hp
    k_agent, k_env, k_noise, k_rng = jax.random.split(key, 4)
    env_state = jax.vmap(self.env.reset)(jax.random.split(k_env, tc.num_envs))
    agent = self._init_agent(k_agent)
    return TrainState(
        agent=agent,
        hp=hp,
        buffer=jax.vmap(lambda _: replay.init(self._example_transition(), tc.buffer_size // self.num_shards))(
            jnp.arange(self.num_shards)),
        env_state=env_state,
        noise=noise_lib.init(k_noise, tc.num_envs, self.action_size, self.td3_config, hp),
        obs_stats=normalizer.init(self.obs_size),
        rng=k_rng,
        iteration=jnp.int32(0),
        episodes=jnp.int32(0), falls=jnp.int32(0), nonfinite=jnp.int32(0),
        learner_return=jnp.zeros((tc.num_envs,), jnp.float32),
        recent_returns=jnp.zeros((RECENT,), jnp.float32),
        recent_pos=jnp.int32(0), recent_count=jnp.int32(0),
        guard=guard_lib.init(agent),
    )

  def _init_agent(self, k_agent: jax.Array) -> td3.TD3State:
    return td3.init(k_agent, self.obs_size, self.action_size, self.nets, self.td3_config)

  def _initial_policy(self, key: jax.Array):
    """(obs_stats, policy params) of `_init(key)`'s state, from its agent key alone."""
    return normalizer.init(self.obs_size), td3.policy_params(self._init_agent(jax.random.split(key, 4)[0]))

  def buffer_bytes(self) -> int:
    """Replay bytes on the device, all learners."""
    ex = self._example_transition()
    row = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(ex))
    return row * self.train_config.buffer_size * max(self.population, 1)

  def normalize(self, stats: normalizer.RunningStats, obs: jax.Array) -> jax.Array:
    return normalizer.normalize(stats, obs) if self.train_config.normalize_obs else obs

  def policy(self, actor_params, stats, obs):
    """Deterministic action of the current actor on raw observations [N, D]."""
    return self.nets.actor.apply(actor_params, self.normalize(stats, obs))

  def _evaluate(self, actor_params, stats, inputs) -> Dict[str, jax.Array]:
    return self.gait.run(lambda obs: self.policy(actor_params, stats, obs), inputs)

  # ----- one iteration (its two parts: mjx_quad/train/iteration.py) -----------
  def _iteration(self, ts: TrainState) -> Tuple[TrainState, Dict[str, jax.Array]]:
    self.num_traces += 1
    return collect_learn.run_parts(self._collect, self._learn, ts)

  def _split_iteration(self, ts: TrainState) -> Tuple[TrainState, Dict[str, jax.Array]]:
    return collect_learn.run_parts(self.collect, self.learn, ts)

  def _traced_collect(self, ts: TrainState):  # split_iteration: a trace of collect is one of the iteration
    self.num_traces += 1
    return self._collect(ts)

  def _collect(self, ts: TrainState) -> Tuple[TrainState, Dict[str, jax.Array]]:
    return collect_learn.collect(self, ts)

  def _learn(self, ts: TrainState) -> Tuple[TrainState, Dict[str, jax.Array]]:
    return collect_learn.learn(self, ts)

  # ----- checkpointable part -------------------------------------------------
  def checkpoint_tree(self, ts: TrainState) -> Dict[str, Any]:
    """What a checkpoint of this run holds (`train_state.checkpoint_tree`)."""
    return train_state.checkpoint_tree(ts, self.train_config.save_buffer)

  def from_checkpoint_tree(self, ts: TrainState, tree: Dict[str, Any]) -> TrainState:
    return train_state.from_checkpoint_tree(ts, tree)

  def reset_guard(self, ts: TrainState) -> TrainState:
    """`ts` with a fresh divergence guard whose last finite state is its agent (after a resume)."""
    return ts.replace(guard=guard_lib.init(ts.agent))
