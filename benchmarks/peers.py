"""Peers on the same env: Brax's own SAC and PPO trainers vs our TD3, same robots, same budget.

Each method trains on `QuadrupedEnv` (the seed scenario unless told otherwise) with N robots
for about `budget_s` seconds of wall clock, compilation included (the clock starts before the
trainer is built, as a user would time `train()`). Every `budget_s / (num_evals - 1)` the
policy is evaluated with Brax's own `acting.Evaluator` (deterministic actions, `num_eval_envs`
fresh robots, one episode each of at most `episode_steps` steps; `eval/episode_reward` = mean
episode return), so all three are judged by the same yardstick. Brax trainers are stopped by
raising from their `progress_fn` once the budget is spent.

How the env meets Brax (checked against brax 0.14.2's source):
  * `brax.envs.training.wrap` = VmapWrapper -> EpisodeWrapper(episode_length) ->
    AutoResetWrapper; we pass the base `QuadrupedEnv`, not our `AutoReset`.
  * `reset(rng)` / `step(state, action)` for one robot, `observation_size` (int),
    `action_size` (12): as Brax expects.
  * INCOMPATIBILITY: Brax's `EvalWrapper` adds `metrics['reward']` at reset and
    `EpisodeWrapper` scans `step` (action_repeat) with the state as carry, so `step` must keep
    every metric key it is given; `QuadrupedEnv.step` builds a fresh metrics dict, and the
    eval unroll fails ("carry input and carry output must have the same pytree structure").
    `KeepMetrics` below keeps the incoming keys (a one-line change in `env.step` would too).
  * Brax's AutoResetWrapper resets a finished robot to ITS FIRST state (`first_pipeline_state`)
    and leaves `info` alone: the fault drawn at the first reset is kept for the whole run and
    the initial-pose noise is not redrawn. For the seed scenario (FR_knee free from t = 0) the
    fault is the same anyway; with `fault='random'` each Brax robot would keep one fault.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, Dict, List, Optional

import jax
import numpy as np
from brax import envs as brax_envs
from brax.envs.base import Wrapper
from brax.training import acting

from benchmarks import brax_compat
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.env import QuadrupedEnv
from mjx_quad.rewards import DEFAULT_TARGET_RETURN
from mjx_quad.training import Trainer

brax_compat.install()


class KeepMetrics(Wrapper):
  """Keeps metric keys that wrappers add (Brax's EvalWrapper adds 'reward') through `step`."""

  def step(self, state, action):
    nxt = self.env.step(state, action)
    return nxt.replace(metrics={**state.metrics, **nxt.metrics})


class _TimeUp(Exception):
  pass


@dataclasses.dataclass
class Curve:
  """(seconds since start, env steps, eval return) at each evaluation, and training rates."""
  method: str
  num_envs: int
  points: List[Dict[str, float]] = dataclasses.field(default_factory=list)
  epoch_sps: List[float] = dataclasses.field(default_factory=list)  # env steps/s, per epoch
  stop: str = ""
  config: Dict[str, Any] = dataclasses.field(default_factory=dict)

  def summary(self, levels: Dict[str, float]) -> Dict[str, Any]:
    rets = [p["eval_return"] for p in self.points]
    # the first epoch's rate includes compilation: report the later ones where there are any
    steady = self.epoch_sps[1:] or self.epoch_sps
    out = {"row": "peer", "method": self.method, "num_envs": self.num_envs,
           "env_steps_per_s": float(np.median(steady)) if steady else float("nan"),
           "sps_includes_compile": len(self.epoch_sps) < 2,
           "evals": len(self.points), "best_return": max(rets) if rets else float("nan"),
           "final_return": rets[-1] if rets else float("nan"),
           "env_steps": self.points[-1]["env_steps"] if self.points else 0,
           "wall_s": self.points[-1]["t"] if self.points else float("nan"),
           "stop": self.stop, "curve": self.points, "config": self.config}
    for name, level in levels.items():
      out[f"time_to_{name}_s"] = next((p["t"] for p in self.points if p["eval_return"] >= level), None)
    return out


def brax_env(env_config: EnvConfig) -> Wrapper:
  return KeepMetrics(QuadrupedEnv(env_config))


# ----- configurations -------------------------------------------------------------------
def sac_kwargs(n: int, episode_steps: int, smoke: bool) -> Dict[str, Any]:
  """Brax SAC at our update-to-data ratio: 1 update of batch B per N env steps (ours: G = K)."""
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
             num_evals: int = 10, smoke: bool = False, seed: int = 0,
             say: Callable[[str], None] = print) -> Curve:
  if algo == "sac":
    from brax.training.agents.sac import train as trainer_mod
    kw = sac_kwargs(n, env_config.episode_steps, smoke)
  elif algo == "ppo":
    from brax.training.agents.ppo import train as trainer_mod
    kw = ppo_kwargs(n, env_config.episode_steps, smoke)
  else:
    raise ValueError(f"unknown brax trainer {algo!r}")
  num_timesteps = _num_timesteps(algo, kw, est_sps, budget_s, num_evals, smoke)
  curve = Curve(method=f"brax_{algo}", num_envs=n,
                config=dict(kw, num_timesteps=num_timesteps, num_evals=num_evals))
  t0 = time.perf_counter()

  def progress(step, metrics):
    t = time.perf_counter() - t0
    ret = float(metrics.get("eval/episode_reward", float("nan")))
    curve.points.append({"t": t, "env_steps": int(step), "eval_return": ret})
    if "training/sps" in metrics:
      curve.epoch_sps.append(float(metrics["training/sps"]))
    say(f"    {curve.method:9s} t={t:7.1f}s steps={int(step):>11,d} eval_return={ret:8.3f}")
    if not smoke and t >= budget_s:
      raise _TimeUp()

  env = brax_env(env_config)
  try:
    trainer_mod.train(env, num_timesteps=num_timesteps, num_evals=num_evals, seed=seed,
                      progress_fn=progress, **kw)
    curve.stop = "all steps done"
  except _TimeUp:
    curve.stop = "time budget"
  return curve


# ----- ours, judged by the same evaluator ---------------------------------------------
def run_ours(env_config: EnvConfig, n: int, budget_s: float, num_evals: int = 10,
             smoke: bool = False, seed: int = 0, train_overrides: Optional[Dict[str, Any]] = None,
             say: Callable[[str], None] = print) -> Curve:
  t0 = time.perf_counter()
  tc_kw = dict(num_envs=n, seed=seed)
  if smoke:
    tc_kw.update(batch_size=16, buffer_size=4096, warmup_steps=0)
  tc_kw.update(train_overrides or {})
  tc = TrainConfig(**tc_kw)
  trainer = Trainer(env_config, TD3Config(), tc)
  curve = Curve(method="ours_td3", num_envs=n,
                config={"num_envs": n, "env_steps_per_iter": tc.env_steps_per_iter,
                        "updates_per_iter": tc.updates_per_iter, "batch_size": tc.batch_size,
                        "buffer_size": tc.buffer_size, "warmup_steps": tc.warmup_steps,
                        "num_evals": num_evals})
  num_eval_envs = n if smoke else 128
  evaluator = acting.Evaluator(
      brax_envs.training.wrap(brax_env(env_config), episode_length=env_config.episode_steps),
      lambda params: (lambda obs, key: (trainer.policy(params[1], params[0], obs), {})),
      num_eval_envs=num_eval_envs, episode_length=env_config.episode_steps, action_repeat=1,
      key=jax.random.PRNGKey(seed + 7))
  ts = trainer.init(jax.random.PRNGKey(seed))
  steps_per_iter = n * tc.env_steps_per_iter
  it = 0

  def evaluate():
    m = evaluator.run_evaluation((ts.obs_stats, ts.agent.actor_params), {})
    t = time.perf_counter() - t0
    ret = float(m["eval/episode_reward"])
    curve.points.append({"t": t, "env_steps": it * steps_per_iter, "eval_return": ret})
    say(f"    {curve.method:9s} t={t:7.1f}s steps={it * steps_per_iter:>11,d} eval_return={ret:8.3f}")

  evaluate()
  every = budget_s / max(num_evals - 1, 1)
  smoke_iters = max(2, math.ceil(tc.batch_size / steps_per_iter) + 1)
  while True:
    t_epoch, it_epoch = time.perf_counter(), it
    while True:
      ts, m = trainer.iteration(ts)
      it += 1
      jax.block_until_ready(m["episodes"])
      if smoke:
        if it - it_epoch >= smoke_iters:
          break
      elif time.perf_counter() - t_epoch >= every:
        break
    curve.epoch_sps.append((it - it_epoch) * steps_per_iter / (time.perf_counter() - t_epoch))
    evaluate()
    if smoke and len(curve.points) >= num_evals:
      curve.stop = "smoke evals done"
      break
    if not smoke and curve.points[-1]["t"] >= budget_s:
      curve.stop = "time budget"
      break
  return curve


def compare(curves: List[Curve], target: float) -> List[Dict[str, Any]]:
  """Summaries with the time each method took to reach (a) the documented target return and
  (b) the best return that EVERY method reached ('common'), the fair "same return" level."""
  bests = [max(p["eval_return"] for p in c.points) for c in curves if c.points]
  levels = {"target": target}
  if bests:
    levels["common"] = min(bests)
  rows = [c.summary(levels) for c in curves]
  for r in rows:
    r["target_return"] = target
    r["common_return"] = levels.get("common")
  return rows


def run_all(n: int, budget_s: float, est_env_sps: float, est_train_sps: float,
            num_evals: int = 10, smoke: bool = False, methods=("ours", "sac", "ppo"),
            env_config: Optional[EnvConfig] = None,
            say: Callable[[str], None] = print) -> List[Dict[str, Any]]:
  env_config = env_config or (EnvConfig(episode_steps=50) if smoke else EnvConfig())
  curves = []
  for method in methods:
    say(f"  peer {method} at {n} robots, budget {budget_s:g}s")
    if method == "ours":
      curves.append(run_ours(env_config, n, budget_s, num_evals, smoke, say=say))
    else:
      est = est_train_sps if method == "sac" else est_env_sps
      curves.append(run_brax(method, env_config, n, budget_s, est, num_evals, smoke, say=say))
  target = DEFAULT_TARGET_RETURN[env_config.reward]
  return compare(curves, target)
