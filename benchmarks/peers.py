"""Peers on the same env: ours (the default recipe) vs Brax's own SAC and PPO, same robots, same budget.

Each method trains with N robots for about `budget_s` seconds of wall clock, compilation and
evaluations included (the clock starts before the trainer is built, as a user would time
`train()`). Ours trains as `train.py` does by default, `--preset fast` (`mjx_quad/presets.py`):
its GPU form when jax's backend is not the CPU, else its CPU form, with N robots. The preset's env
overrides (K1 = 5 speed weight, fall penalty, FR knee faults with onsets over 0..12 s, whatever the
common env's fault; its observation fields give way to the common env's, and its track reward
with them where the common env does not observe the path error: `TRACK_FIELDS`) make OUR training
env; its run-length fields (max_time_s, max_episodes, total_steps, eval_every_s, eval_episodes)
are dropped: the budget and the evaluations below govern.
Ours compiles its training iteration in a thread while its step-0 eval runs (on a GPU, and in
`smoke` runs that test the path; lazily on a CPU, where the two compiles would share the cores), as
`train.py` compiles its gait eval beside its first iteration: the clock still starts before the
trainer is built, and Brax's trainers compile as Brax ships them.
The curve's config records ours' recipe and whether its iteration compiled ahead. Brax SAC and
PPO train on the common env (the seed scenario unless told otherwise).

Every method is judged on the common env by one yardstick (`peer_gait.GaitEvaluator`), every
`budget_s / (num_evals - 1)` s: Brax's `acting.Evaluator` (deterministic actions, `num_eval_envs`
fresh robots, one episode each of at most `episode_steps` steps; eval_return = mean episode
return), then the project's gait eval of the same deterministic policy (`mjx_quad.gait_eval`:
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
from typing import Any, Callable, Dict, List, Optional, Tuple

import jax
from brax import envs as brax_envs
from brax.envs.base import Wrapper

from benchmarks import brax_compat, peer_gait
from benchmarks.peer_curves import Curve, compare
from mjx_quad import background, gait_eval, hparams, presets
from mjx_quad.agent import td3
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


def brax_env(env_config: EnvConfig) -> Wrapper:
  return KeepMetrics(QuadrupedEnv(env_config))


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


# the preset's fields about how long a train.py run lasts and how it evaluates: the peers' budget
# and evaluations govern here instead (and N is the peers' robot count)
NOT_HERE = ("num_envs", "max_time_s", "max_episodes", "total_steps", "eval_every_s", "eval_episodes")
# the preset's env fields that change the observation: every method is judged on the common env's
OBS_FIELDS = ("observe_fault", "observe_path", "history")
# the track reward pays the path x = v_target*t, which a policy follows only if it sees the path
# error: where the common env hides it, ours trains the preset's learner on the seed reward (with
# the preset's K, fall penalty and faults), as the GPU default did before it took the track reward
TRACK_FIELDS = ("reward",) + tuple(hparams.inert_env_fields(EnvConfig(reward="seed")))


def ours_configs(env_config: EnvConfig, n: int, seed: int = 0, smoke: bool = False,
                 has_gpu: Optional[bool] = None) -> Tuple[EnvConfig, TD3Config, TrainConfig, Dict[str, Any]]:
  """Ours' training env and configs: the default preset (GPU form unless jax runs on the CPU) on
  top of the common env, N robots; smoke: tiny batches on top. Returns (..., recipe record)."""
  has_gpu = jax.default_backend() != "cpu" if has_gpu is None else has_gpu
  o = presets.overrides(presets.DEFAULT, has_gpu)
  train = {k: v for k, v in o["train"].items() if k not in NOT_HERE}
  train.update(num_envs=n, seed=seed)
  if smoke:
    train.update(batch_size=16, buffer_size=4096, warmup_steps=0)
  drop_env = OBS_FIELDS + (TRACK_FIELDS if o["env"].get("reward") == "track" and not env_config.observe_path
                           else ())
  env = {k: v for k, v in o["env"].items() if k not in drop_env}
  dropped = {k: v for k, v in o["train"].items() if k in NOT_HERE}
  dropped.update({k: v for k, v in o["env"].items() if k in drop_env})
  recipe = {"preset": presets.DEFAULT, "form": "gpu" if has_gpu else "cpu", "env": env,
            "td3": o["td3"], "train": train, "dropped": dropped}
  return (dataclasses.replace(env_config, **env), TD3Config(**o["td3"]), TrainConfig(**train), recipe)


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
             say: Callable[[str], None] = print) -> Curve:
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
                config=dict(kw, num_timesteps=num_timesteps, num_evals=num_evals, train_env=env_config.fault))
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
    with peer_gait.evaluators(gait):  # Brax's own evaluator, plus the gait eval
      trainer_mod.train(env, num_timesteps=num_timesteps, num_evals=num_evals, seed=seed,
                        progress_fn=progress, **kw)
    curve.stop = "all steps done"
  except _TimeUp:
    curve.stop = "time budget"
  return curve


# ----- ours, judged by the same evaluator ---------------------------------------------
def run_ours(env_config: EnvConfig, n: int, budget_s: float, gait: gait_eval.GaitEval,
             num_evals: int = 10, smoke: bool = False, seed: int = 0,
             train_overrides: Optional[Dict[str, Any]] = None, compile_ahead: Optional[bool] = None,
             say: Callable[[str], None] = print) -> Curve:
  """Ours trains on the default recipe's env (`ours_configs`); evaluated on `env_config`.
  compile_ahead: compile the training iteration in a thread during the step-0 eval (None: unless
  jax runs on the CPU, but in `smoke` runs)."""
  t0 = time.perf_counter()
  train_env, td3_cfg, tc, recipe = ours_configs(env_config, n, seed, smoke)
  tc = dataclasses.replace(tc, **(train_overrides or {}))
  trainer = Trainer(train_env, td3_cfg, tc)
  if trainer.obs_size != gait.env.observation_size:
    raise ValueError(f"ours' training obs ({trainer.obs_size}) differs from the eval env's "
                     f"({gait.env.observation_size})")
  curve = Curve(method="ours_td3", num_envs=n,
                config={"recipe": recipe, "train_env": train_env.fault, "num_envs": n,
                        "env_steps_per_iter": tc.env_steps_per_iter, "updates_per_iter": tc.updates_per_iter,
                        "batch_size": tc.batch_size, "buffer_size": tc.buffer_size,
                        "warmup_steps": tc.warmup_steps, "num_evals": num_evals})
  if compile_ahead is None:
    compile_ahead = smoke or jax.default_backend() != "cpu"
  curve.config["compile_ahead"] = compile_ahead
  evaluator = peer_gait.GaitEvaluator(
      brax_envs.training.wrap(brax_env(env_config), episode_length=env_config.episode_steps),
      lambda params: (lambda obs, key: (trainer.policy(params[1], params[0], obs), {})),
      num_eval_envs=n if smoke else 128, episode_length=env_config.episode_steps, action_repeat=1,
      key=jax.random.PRNGKey(seed + 7), gait=gait)
  ts = trainer.init(jax.random.PRNGKey(seed))
  curve.config["setup_s"] = round(time.perf_counter() - t0, 2)  # configs, Trainer, evaluator, trainer.init
  steps_per_iter = n * tc.env_steps_per_iter
  it = 0

  def evaluate():  # the policy ours evaluates and exports (the averaged actor where kept)
    m = evaluator.run_evaluation((ts.obs_stats, td3.policy_params(ts.agent)), {})
    curve.record(time.perf_counter() - t0, it * steps_per_iter, m, say)

  # the AOT executable keeps the jit's donation of the state; it reads ts, which the eval only reads
  ahead = background.Background(lambda s: trainer.iteration.lower(s).compile(), ts) if compile_ahead else None
  try:
    evaluate()
  finally:  # an error or Ctrl-C in the eval leaves no compile running behind it
    if ahead:
      ahead.join()
  step = ahead.wait() if ahead else trainer.iteration
  if ahead:  # which of the two bounds the start-up: the step-0 eval (its point's t) or this compile
    curve.config["iteration_compile_s"] = round(ahead.seconds, 2)
    say(f"    ours_td3  t= {time.perf_counter() - t0:6.1f}s iteration compiled beside the step-0 eval "
        f"in {ahead.seconds:.1f}s (setup {curve.config['setup_s']:.1f}s, step-0 eval done at "
        f"{curve.points[0]['t']:.1f}s)")
  every = budget_s / max(num_evals - 1, 1)
  smoke_iters = max(2, math.ceil(tc.batch_size / steps_per_iter) + 1)
  while True:
    t_epoch, it_epoch = time.perf_counter(), it
    while True:
      ts, m = step(ts)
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


def run_all(n: int, budget_s: float, est_env_sps: float, est_train_sps: float,
            num_evals: int = 10, smoke: bool = False, methods=("ours", "sac", "ppo"),
            env_config: Optional[EnvConfig] = None, gait_episodes: int = 16, seed: int = 0,
            say: Callable[[str], None] = print) -> List[Dict[str, Any]]:
  """Each of `methods` for `budget_s` at `n` robots, trained from `seed`; the compared rows."""
  env_config = env_config or (EnvConfig(episode_steps=50) if smoke else EnvConfig())
  gait = peer_gait.make_gait(env_config, gait_episodes)
  curves = []
  for method in methods:
    say(f"  peer {method} at {n} robots, budget {budget_s:g}s, gait eval {len(gait.cases)} cases x "
        f"{gait.episodes} starts")
    if method == "ours":
      curves.append(run_ours(env_config, n, budget_s, gait, num_evals, smoke, seed=seed, say=say))
    else:
      est = est_train_sps if method == "sac" else est_env_sps
      curves.append(run_brax(method, env_config, n, budget_s, est, gait, num_evals, smoke, seed=seed, say=say))
  target = DEFAULT_TARGET_RETURN[env_config.reward]
  return [dict(r, budget_s=budget_s, seed=seed) for r in compare(curves, target, gait)]
