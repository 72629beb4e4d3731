"""Peers on the same env: ours (the default recipe) vs Brax's own SAC and PPO, same robots, same budget.

Each method trains with N robots for about `budget_s` seconds of wall clock, compilation and
evaluations included (the clock starts before the trainer is built, as a user would time
`train()`). Ours trains as `train.py` does by default, `--preset fast`, on its own training env
over the common one, and starts as `benchmarks/peer_ours.py` says; Brax's trainers compile as
Brax ships them. Brax SAC and PPO train on the common env (the seed scenario unless told otherwise).

Every method is judged on the common env by one yardstick (`peer_gait.GaitEvaluator`), every
`budget_s / (num_evals - 1)` s: Brax's `acting.Evaluator` (deterministic actions, `num_eval_envs`
fresh robots, one episode each of at most `episode_steps` steps; eval_return = mean episode
return), then the project's gait eval of the same deterministic policy (`mjx_quad.evaluate.gait`:
`gait_episodes` fixed starts per case, the seed fault from t = 0 and the healthy robot; success =
the worst case's share of robots still up after the whole episode and within +-20 % of the target
speed, the training stop rule's test). Both evals' time counts inside every method's budget alike;
`env_steps_per_s` excludes them. Reported per method: env steps/s, the curve [(t, env_steps,
eval_return, gait_success, gait_speed, the two evals' seconds)], time to the documented target
return and to the best return every method reached ('common'), and `time_to_gait_s`, the first
eval with gait success >= 95 % (None if never). Brax trainers are stopped by raising from their
`progress_fn` once the budget is spent.

How the env meets Brax (checked against brax 0.14.2's source):
  * `brax.envs.training.wrap` = VmapWrapper -> EpisodeWrapper(episode_length) ->
    AutoResetWrapper; we pass the base `QuadrupedEnv`, not our `AutoReset`.
  * `reset(rng)` / `step(state, action)` for one robot, `observation_size` (int),
    `action_size` (12): as Brax expects. The policy sees the base env's raw `obs`, as in the gait
    eval (see `peer_gait`).
  * INCOMPATIBILITY: Brax's `EvalWrapper` adds `metrics['reward']` at reset and
    `EpisodeWrapper` scans `step` (action_repeat) with the state as carry, so `step` must keep
    every metric key it is given; `QuadrupedEnv.step` builds a fresh metrics dict, and the
    eval unroll fails ("carry input and carry output must have the same pytree structure").
    `brax_compat.KeepMetrics` keeps the incoming keys (a one-line change in `env.step` would too).
  * Brax's AutoResetWrapper resets a finished robot to ITS FIRST state (`first_pipeline_state`)
    and leaves `info` alone: the fault drawn at the first reset is kept for the whole run and
    the initial-pose noise is not redrawn. For the seed scenario (FR_knee free from t = 0) the
    fault is the same anyway; with `fault='random'` each Brax robot would keep one fault.
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

from benchmarks import brax_compat, peer_gait
from benchmarks.brax_compat import brax_env
from benchmarks.peer_curves import Curve, compare
from benchmarks.peer_ours import run_ours
from mjx_quad.evaluate import gait as gait_eval
from mjx_quad.config import EnvConfig, TrainConfig
from mjx_quad.sim.rewards import DEFAULT_TARGET_RETURN

brax_compat.install()


class _TimeUp(Exception):
  pass


# ----- configurations -------------------------------------------------------------------
def sac_kwargs(n: int, episode_steps: int, smoke: bool) -> Dict[str, Any]:
  """Brax SAC at the dataclass defaults' update-to-data ratio (G = K: 1 update of B = 8192 per N
  env steps, 1M buffer); ours' fast recipe does 4 updates of 16384 per N env steps on a GPU."""
  tc = TrainConfig()
  if smoke:
    return dict(num_envs=n, batch_size=16, min_replay_size=16, max_replay_size=4096,
                grad_updates_per_step=1, num_eval_envs=n, episode_length=episode_steps,
                normalize_observations=True, deterministic_eval=True)
  return dict(num_envs=n, batch_size=tc.batch_size, min_replay_size=tc.batch_size,
              max_replay_size=tc.buffer_size, grad_updates_per_step=1, learning_rate=3e-4,
              discounting=0.99, reward_scaling=1.0, tau=0.005, num_eval_envs=128,
              episode_length=episode_steps, normalize_observations=True, deterministic_eval=True)


def ppo_kwargs(n: int, episode_steps: int, smoke: bool) -> Dict[str, Any]:
  """Brax PPO as MuJoCo Playground's locomotion configs: one minibatch pass covers all N robots."""
  if smoke:
    return dict(num_envs=n, batch_size=max(n // 2, 1), num_minibatches=2, unroll_length=5,
                num_updates_per_batch=1, num_eval_envs=n, episode_length=episode_steps,
                normalize_observations=True, deterministic_eval=True)
  mb = min(32, n)
  return dict(num_envs=n, batch_size=n // mb, num_minibatches=mb, unroll_length=20,
              num_updates_per_batch=4, learning_rate=3e-4, entropy_cost=1e-2, discounting=0.97,
              gae_lambda=0.95, clipping_epsilon=0.2, max_grad_norm=1.0, reward_scaling=1.0,
              num_eval_envs=128, episode_length=episode_steps, normalize_observations=True,
              deterministic_eval=True)


def _num_timesteps(algo: str, kw: Dict[str, Any], est_sps: float, budget_s: float, num_evals: int,
                   smoke: bool) -> int:
  """Enough steps to outlast the budget at the estimated rate (the budget stops the run)."""
  n = kw["num_envs"]
  if algo == "sac":
    per_epoch_unit = n
    prefill = math.ceil(kw["min_replay_size"] / n) * n
  else:
    per_epoch_unit = kw["batch_size"] * kw["num_minibatches"] * kw["unroll_length"]
    prefill = 0
  epochs = max(num_evals - 1, 1)
  if smoke:
    return prefill + epochs * per_epoch_unit * 2
  steps_per_epoch = max(est_sps * budget_s / epochs, per_epoch_unit)
  steps_per_epoch = math.ceil(steps_per_epoch / per_epoch_unit) * per_epoch_unit
  return prefill + epochs * steps_per_epoch


# ----- Brax trainers -------------------------------------------------------------------
def run_brax(algo: str, env_config: EnvConfig, n: int, budget_s: float, est_sps: float,
             gait: gait_eval.GaitEval, num_evals: int = 10, smoke: bool = False, seed: int = 0,
             eval_compile: str = "serial", say: Callable[[str], None] = print) -> Curve:
  if algo == "sac":
    from brax.training.agents.sac import train as trainer_mod
    kw = sac_kwargs(n, env_config.episode_steps, smoke)
  elif algo == "ppo":
    from brax.training.agents.ppo import train as trainer_mod
    kw = ppo_kwargs(n, env_config.episode_steps, smoke)
  else:
    raise ValueError(f"unknown brax trainer {algo!r}")
  assert kw["deterministic_eval"], "the gait eval judges the deterministic policy"
  num_timesteps = _num_timesteps(algo, kw, est_sps, budget_s, num_evals, smoke)
  curve = Curve(method=f"brax_{algo}", num_envs=n,
                config=dict(kw, num_timesteps=num_timesteps, num_evals=num_evals, train_env=env_config.fault,
                            eval_compile=eval_compile))
  t0 = time.perf_counter()

  def progress(step, metrics):
    t = time.perf_counter() - t0
    curve.record(t, step, metrics, say)
    if "training/sps" in metrics:
      curve.epoch_sps.append(float(metrics["training/sps"]))
    if not smoke and t >= budget_s:
      raise _TimeUp()

  env = brax_env(env_config)
  try:
    with peer_gait.evaluators(gait, eval_compile):  # Brax's own evaluator, plus the gait eval
      trainer_mod.train(env, num_timesteps=num_timesteps, num_evals=num_evals, seed=seed,
                        progress_fn=progress, **kw)
    curve.stop = "all steps done"
  except _TimeUp:
    curve.stop = "time budget"
  return curve


def run_all(n: int, budget_s: float, est_env_sps: float, est_train_sps: float,
            num_evals: int = 10, smoke: bool = False, methods=("ours", "sac", "ppo"),
            env_config: Optional[EnvConfig] = None, gait_episodes: int = 16, seed: int = 0,
            ours_start: Optional[str] = None, ours_xla_options: Sequence[str] = (),
            ours_split_iteration: bool = False, eval_compile: Optional[str] = None,
            say: Callable[[str], None] = print) -> List[Dict[str, Any]]:
  """Each of `methods` for `budget_s` at `n` robots, trained from `seed`; the compared rows.
  ours_xla_options: ('name=value', ...), XLA compile options of ours' own jits (TrainConfig.xla_options).
  ours_split_iteration: ours' iteration as two jits compiled side by side (TrainConfig.split_iteration).
  eval_compile: how the yardstick's first eval compiles its two parts, alike for every method
  ('serial' | 'parallel': `peer_gait.GaitEvaluator`'s compile_parts; None: parallel on a GPU,
  serial on the CPU, `peer_gait.default_compile_parts`)."""
  eval_compile = peer_gait.default_compile_parts(eval_compile)
  env_config = env_config or (EnvConfig(episode_steps=50) if smoke else EnvConfig())
  gait = peer_gait.make_gait(env_config, gait_episodes)
  curves = []
  for method in methods:
    say(f"  peer {method} at {n} robots, budget {budget_s:g}s, gait eval {len(gait.cases)} cases x "
        f"{gait.episodes} starts")
    if method == "ours":
      train = {}  # ours' TrainConfig overrides
      if ours_xla_options:
        train["xla_options"] = tuple(ours_xla_options)
      if ours_split_iteration:
        train["split_iteration"] = True
      curves.append(run_ours(env_config, n, budget_s, gait, num_evals, smoke, seed=seed, start=ours_start,
                             train_overrides=train or None,
                             eval_compile=eval_compile, say=say))
    else:
      est = est_train_sps if method == "sac" else est_env_sps
      curves.append(run_brax(method, env_config, n, budget_s, est, gait, num_evals, smoke, seed=seed,
                             eval_compile=eval_compile, say=say))
  target = DEFAULT_TARGET_RETURN[env_config.reward]
  return [dict(r, budget_s=budget_s, seed=seed) for r in compare(curves, target, gait)]
