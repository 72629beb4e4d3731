"""The jitted training iteration: K env steps of all robots, then G TD3 updates.

    TrainState --iteration--> TrainState, metrics       (one jax.jit, state donated)

(TrainConfig.split_iteration: the same as two donated jits, `collect` (1.) then `learn` (2.),
which `Trainer.compile_iteration` compiles side by side.)

One iteration:
  1. lax.scan over K control steps: actor(normalised obs) + exploration noise
     (uniform random actions during warm-up) -> vmapped env.step with
     auto-reset -> Transition(obs, action, reward, final_obs, terminated,
     truncated) inserted into the device ring buffer; noise reset for finished
     robots; running observation statistics updated.
  2. lax.scan over G TD3 updates on minibatches sampled as one [G, B] block,
     observations normalised with the current statistics.
The state itself and its checkpoint tree are mjx_quad/train_state.py. The Python
loop outside (mjx_quad/runner.py) only logs, evaluates, checkpoints and tests the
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

from mjx_quad import background, fault_mix, faults, gait_eval, hparams, normalizer, replay, train_state, xla_options
from mjx_quad.agent import noise as noise_lib
from mjx_quad.agent import td3
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.auto_reset import AutoReset
from mjx_quad.env import QuadrupedEnv
from mjx_quad.train_state import (RECENT, Member, TrainState, push_recent, step_budget,  # noqa: F401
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
    self.nets = td3.make_networks(self.action_size, td3_config)
    self.members = tuple(members) if members else (Member(train_config.seed),)
    self.population = len(self.members) if members else 0  # 0: one learner, no member axis
    if self.population and num_shards > 1:
      raise ValueError("a population runs on one device: use --devices 1 with --population/--sweep")
    hps = [hparams.make(env_config, td3_config, dict(m.overrides)) for m in self.members]
    self.hp = hps[0]  # the single learner's (population: member 0's)
    self.member_hp = hparams.stack(hps)
    self._config_hp = hparams.defaults(env_config, td3_config)  # Python floats: what the env pays
    self.gait = gait_eval.GaitEval(self.base_env, gait_eval.cases_for(env_config),
                                   train_config.eval_episodes)
    if self.mixing and tuple(self.gait.cases) != faults.condition_names():
      raise AssertionError("the fault mix reads the gait eval's cases as faults.condition_names()")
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
    return functools.partial(_run_parts, collect, learn.wait())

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

  def run_evaluation(self, ts: "TrainState", online: bool = False) -> Dict[str, jax.Array]:
    """The gait eval of every learner's deterministic policy ([C] leaves, or [P, C]): the policy
    it exports (`td3.policy_params`), or with `online` the online actor."""
    params = ts.agent.actor_params if online else td3.policy_params(ts.agent)  # the same tree
    return (self._evaluate_compiled or self.evaluate)(params, ts.obs_stats, self.gait.inputs)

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
    return TrainState(
        agent=self._init_agent(k_agent),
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

  # ----- one iteration --------------------------------------------------------
  def _env_step(self, ts: TrainState, k: jax.Array):
    tc, cfg = self.train_config, self.td3_config
    rng, k_noise, k_rand, k_reset = jax.random.split(ts.rng, 4)
    obs = ts.env_state.obs
    noise_state, eps = noise_lib.sample(ts.noise, k_noise, cfg, ts.hp)
    action = jnp.clip(self.policy(ts.agent.actor_params, ts.obs_stats, obs) + eps, -1.0, 1.0)
    env_steps_so_far = (ts.iteration * tc.env_steps_per_iter + k) * tc.num_envs
    warm = env_steps_so_far < tc.warmup_steps
    action = jnp.where(warm, jax.random.uniform(k_rand, action.shape, minval=-1.0, maxval=1.0), action)
    nxt = jax.vmap(self.env.step)(ts.env_state, action)
    done = nxt.done > 0
    trunc = nxt.info["truncation"]
    # the learner's fall penalty, reward weights and kernel widths replace the env config's (equal
    # unless a population varies them; each acts on its own term, where the reward variant has it)
    reward = hparams.learner_reward(nxt.reward, nxt.metrics, ts.hp, self._config_hp,
                                    self.env_config.reward_weights[3])
    trans = replay.Transition(obs=obs, action=action, reward=reward,
                              next_obs=nxt.info["final_obs"], terminated=nxt.done * (1.0 - trunc),
                              truncated=trunc)
    # returns as this learner is paid them (the env's own episode return is the config's reward)
    ep_return = ts.learner_return + reward
    ring, pos, count = push_recent(ts.recent_returns, ts.recent_pos, ts.recent_count, ep_return, done)
    obs_stats = normalizer.update(ts.obs_stats, obs) if tc.normalize_obs else ts.obs_stats
    # robots [N] -> [S, N/S]: shard s owns robots s*N/S ... (s+1)*N/S - 1 and ring s
    trans = jax.tree.map(lambda x: x.reshape((self.num_shards, -1) + x.shape[1:]), trans)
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

  def _sample(self, buffer: replay.ReplayBuffer, hp: hparams.HParams, key: jax.Array) -> replay.Transition:
    """One iteration's G minibatches [G, B, ...] from the S shards' rings (B/S from each); with
    `n_step` > 1 as n-step returns under the learner's own gamma."""
    tc = self.train_config
    S, G = self.num_shards, tc.updates_per_iter
    n, shape = self.td3_config.n_step, (G, tc.batch_size // S)
    if n == 1:
      draw = lambda b, k: replay.sample(b, k, shape)
    else:  # a shard's ring gets its num_envs / S robots' rows in each insert
      draw = lambda b, k: replay.sample_nstep(b, k, shape, n, tc.num_envs // S, hp.gamma)
    per_shard = jax.vmap(draw)(buffer, jax.random.split(key, S))   # [S, G, B/S, ...]
    return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1).reshape((G, tc.batch_size) + x.shape[3:]),
                        per_shard)

  def _updates(self, ts: TrainState):
    rng, k_sample, k_upd = jax.random.split(ts.rng, 3)
    batches = self._sample(ts.buffer, ts.hp, k_sample)                # [G, B, ...]
    if self.batch_sharding is not None:
      batches = jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, self.batch_sharding), batches)
    batches = batches.replace(obs=self.normalize(ts.obs_stats, batches.obs),
                              next_obs=self.normalize(ts.obs_stats, batches.next_obs))
    agent, m = td3.updates_scan(ts.agent, batches, k_upd, self.nets, self.td3_config, ts.hp)
    return ts.replace(agent=agent, rng=rng), m

  def _iteration(self, ts: TrainState) -> Tuple[TrainState, Dict[str, jax.Array]]:
    self.num_traces += 1
    return _run_parts(self._collect, self._learn, ts)

  def _split_iteration(self, ts: TrainState) -> Tuple[TrainState, Dict[str, jax.Array]]:
    return _run_parts(self.collect, self.learn, ts)

  def _traced_collect(self, ts: TrainState):  # split_iteration: a trace of collect is one of the iteration
    self.num_traces += 1
    return self._collect(ts)

  def _collect(self, ts: TrainState) -> Tuple[TrainState, Dict[str, jax.Array]]:
    """The iteration's K env steps of all robots (their metrics averaged over the steps)."""
    ts, step_m = jax.lax.scan(self._env_step, ts, jnp.arange(self.train_config.env_steps_per_iter))
    return ts, jax.tree.map(jnp.mean, step_m)

  def _learn(self, ts: TrainState) -> Tuple[TrainState, Dict[str, jax.Array]]:
    """The iteration's G updates (once the rings hold a minibatch) and its counters."""
    tc = self.train_config

    def skip(ts):
      zeros = jax.eval_shape(lambda t: self._updates(t)[1], ts)
      return ts, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), zeros)

    ready = jnp.min(ts.buffer.size) >= tc.batch_size // self.num_shards
    ts, upd_m = jax.lax.cond(ready, self._updates, skip, ts)
    metrics = {f"td3/{k}": v for k, v in upd_m.items()}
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

  # ----- checkpointable part -------------------------------------------------
  def checkpoint_tree(self, ts: TrainState) -> Dict[str, Any]:
    """What a checkpoint of this run holds (`train_state.checkpoint_tree`)."""
    return train_state.checkpoint_tree(ts, self.train_config.save_buffer)

  def from_checkpoint_tree(self, ts: TrainState, tree: Dict[str, Any]) -> TrainState:
    return train_state.from_checkpoint_tree(ts, tree)


def _run_parts(collect: Callable, learn: Callable, ts: TrainState):
  """One iteration from its two parts: collect's step metrics and learn's, in the key order a jit's
  output dict has (sorted), whichever way it ran."""
  ts, metrics = collect(ts)
  ts, learned = learn(ts)
  return ts, dict(sorted({**metrics, **learned}.items()))
