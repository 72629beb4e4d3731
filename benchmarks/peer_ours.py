"""Ours in the peers benchmark: the default recipe on top of the common env (`ours_configs`) and
its training run, judged by the peers' yardstick (`run_ours`; `benchmarks/peers.py` runs it beside
Brax's SAC and PPO).

Ours trains as `train.py` does by default, `--preset fast` (`mjx_quad/train/presets.py`): its GPU form
when jax's backend is not the CPU, else its CPU form, with N robots. The preset's env overrides
(K1 = 5 speed weight, fall penalty, FR knee faults with onsets over 0..12 s, whatever the common
env's fault; its observation fields give way to the common env's, and its track reward with them
where the common env does not observe the path error: `TRACK_FIELDS`) make OUR training env; its
run-length fields (max_time_s, max_episodes, total_steps, eval_every_s, eval_episodes) are
dropped: the budget and the evaluations govern.
Ours' start-up (`start`, `run.py --peer-ours-start`; the clock starts before the trainer is
built): 'train_first', the default on a GPU and in `smoke` runs (since GPU run 16, where its first
trained eval came sooner: `benchmarks/RESULTS.md`), runs the step-0 eval in a thread while ours
initialises, compiles its iteration (in another thread, from init's shapes, beside init) and
trains (its first epoch lasting until that eval is done: GPU runs 16-17 had the card idle 5-8 s
waiting for it); 'eval_first', the default on a CPU, runs the step-0 eval first,
compiling the iteration in a thread beside it on a GPU and in `smoke` runs (as `train.py` compiles
its gait eval beside its first iteration), lazily on a CPU, where two compiles would share the cores.
The curve's config records ours' recipe, its start mode, whether its iteration compiled ahead,
its XLA compile options (`train_overrides={"xla_options": ...}`, `run.py --peer-ours-xla-options`:
its own jits only, `mjx_quad/xla_options.py`), the yardstick's `eval_compile` (`peer_gait`) and
the start-up's parts (setup_s: up to init's end; iteration_compile_s, and train_first's
iteration_compile_start_s: when that compile began).
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, Dict, Optional, Tuple

import jax
from brax import envs as brax_envs

from benchmarks import peer_gait
from benchmarks.brax_compat import brax_env
from benchmarks.peer_curves import Curve
from mjx_quad.train import background, presets
from mjx_quad.evaluate import gait as gait_eval
from mjx_quad.agent import hparams
from mjx_quad.agent import td3
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.train.trainer import Trainer

# the preset's fields about how long a train.py run lasts and how it evaluates: the peers' budget
# and evaluations govern here instead (and N is the peers' robot count)
START_MODES = ("eval_first", "train_first")  # ours' start-up: `run_ours`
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


def start_mode(start: Optional[str], smoke: bool = False, has_gpu: Optional[bool] = None) -> str:
  """Ours' start-up mode: `start`, or where None 'train_first' on a GPU and in smoke runs, else
  'eval_first'; a name not in START_MODES is a one-line ValueError."""
  if start is None:
    has_gpu = jax.default_backend() != "cpu" if has_gpu is None else has_gpu
    return "train_first" if smoke or has_gpu else "eval_first"
  if start not in START_MODES:
    raise ValueError(f"start must be one of {START_MODES}, got {start!r}")
  return start


def run_ours(env_config: EnvConfig, n: int, budget_s: float, gait: gait_eval.GaitEval,
             num_evals: int = 10, smoke: bool = False, seed: int = 0,
             train_overrides: Optional[Dict[str, Any]] = None, compile_ahead: Optional[bool] = None,
             start: Optional[str] = None, eval_compile: str = "serial",
             say: Callable[[str], None] = print) -> Curve:
  """Ours trains on the default recipe's env (`ours_configs`); evaluated on `env_config`.
  start: 'eval_first' runs the step-0 eval, then trains; compile_ahead: compile the training
  iteration in a thread during that eval (None: unless jax runs on the CPU, but in `smoke` runs).
  'train_first' runs the step-0 eval in a thread, on the untrained policy (`Trainer.initial_policy`,
  from before `init` runs), compiles the iteration in another from init's shapes (`jax.eval_shape`),
  and trains as soon as init has run and the iteration has compiled: the eval's compile and run
  overlap init, the compile and the first epoch, its point keeps the time it ended, and the first
  epoch trains on until that point is in. start None:
  'train_first' unless jax runs on the CPU (where the two compiles would share the cores), but in
  `smoke` runs. eval_compile: the yardstick's `compile_parts` (`peer_gait.GaitEvaluator`)."""
  start = start_mode(start, smoke)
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
  compile_ahead = compile_ahead and start == "eval_first"
  curve.config.update(compile_ahead=compile_ahead, start=start, xla_options=list(tc.xla_options),
                      split_iteration=tc.split_iteration,
                      eval_compile=eval_compile)
  evaluator = peer_gait.GaitEvaluator(
      brax_envs.training.wrap(brax_env(env_config), episode_length=env_config.episode_steps),
      lambda params: (lambda obs, key: (trainer.policy(params[1], params[0], obs), {})),
      num_eval_envs=n if smoke else 128, episode_length=env_config.episode_steps, action_repeat=1,
      key=jax.random.PRNGKey(seed + 7), gait=gait, compile_parts=eval_compile)
  beside = None  # train_first: the step-0 eval's thread, until its point is recorded

  def eval_untrained(key):
    m = evaluator.run_evaluation(trainer.initial_policy(key), {})
    return time.perf_counter() - t0, m

  ahead = None  # train_first: the iteration's compile, from init's shapes, beside init
  if start == "train_first":
    # the step-0 eval judges the policy `init` will hold (`Trainer.initial_policy`, its own arrays:
    # the iteration donates ts), starting while `init` compiles and resets the robots; the
    # iteration needs only the state's shapes to compile, so it compiles beside both
    beside = background.Background(eval_untrained, jax.random.PRNGKey(seed))
    try:
      shapes = jax.eval_shape(trainer.init, jax.random.PRNGKey(seed))
      curve.config["iteration_compile_start_s"] = round(time.perf_counter() - t0, 2)
      ahead = background.Background(trainer.compile_iteration, shapes)
    except BaseException:
      beside.join()
      raise
  try:
    ts = trainer.init(jax.random.PRNGKey(seed))
  except BaseException:  # an error or Ctrl-C here leaves no eval or compile running behind it
    for th in (beside, ahead):
      if th is not None:
        th.join()
    raise
  curve.config["setup_s"] = round(time.perf_counter() - t0, 2)  # configs, Trainer, evaluator, trainer.init
  steps_per_iter = n * tc.env_steps_per_iter
  it = 0

  def policy(ts):  # the policy ours evaluates and exports (the averaged actor where kept)
    return ts.obs_stats, td3.policy_params(ts.agent)

  def evaluate():
    m = evaluator.run_evaluation(policy(ts), {})
    curve.record(time.perf_counter() - t0, it * steps_per_iter, m, say)

  def record_beside():  # the step-0 eval's point, once its thread has ended
    nonlocal beside
    if beside is not None and not beside.is_alive():
      t_end, m = beside.wait()
      curve.record(t_end, 0, m, say)
      beside = None

  if start == "train_first":
    try:
      step, compile_s = ahead.wait(), ahead.seconds
    except BaseException:  # an error or Ctrl-C in the compile leaves no eval running behind it
      beside.join()
      raise
    after = "); training"
  else:
    # the AOT executable keeps the jit's donation of the state; it reads ts, which the eval only reads
    ahead = background.Background(trainer.compile_iteration, ts) if compile_ahead else None
    try:
      evaluate()
    finally:  # an error or Ctrl-C in the eval leaves no compile running behind it
      if ahead:
        ahead.join()
    step = ahead.wait() if ahead else trainer.iteration
    # which of the two bounds the start-up: the step-0 eval (its point's t) or this compile
    compile_s = ahead.seconds if ahead else None
    after = f", step-0 eval done at {curve.points[0]['t']:.1f}s)"
  if compile_s is not None:
    curve.config["iteration_compile_s"] = round(compile_s, 2)
    say(f"    ours_td3  t= {time.perf_counter() - t0:6.1f}s iteration compiled beside the step-0 eval "
        f"in {compile_s:.1f}s (setup {curve.config['setup_s']:.1f}s{after}")
  every = budget_s / max(num_evals - 1, 1)
  smoke_iters = max(2, math.ceil(tc.batch_size / steps_per_iter) + 1)
  try:
    while True:
      t_epoch, it_epoch = time.perf_counter(), it
      while True:
        ts, m = step(ts)
        it += 1
        jax.block_until_ready(m["episodes"])
        record_beside()
        # an epoch lasts `every` (smoke: smoke_iters iterations), and train_first's first one trains
        # on until the step-0 eval's point is in: its eval needs the evaluator that eval compiles,
        # and the card would otherwise idle while it ends (GPU runs 16-17: 5-8 s)
        if beside is not None:
          continue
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
  finally:  # an error or Ctrl-C in training leaves no step-0 eval running behind it
    if beside is not None:
      beside.join()
  return curve
