"""The host loop around the jitted iteration: evaluate, log, checkpoint, export, stop.

Nothing here runs per environment step: the loop dispatches `Trainer.iteration`
and syncs with the device only when it evaluates the gait (every `eval_every_s`),
logs (every `log_every_s`), checkpoints (every `checkpoint_every_s`), or stops.
Ctrl-C (SIGINT) and SIGTERM save a checkpoint and the policy before exiting, so
an interruption loses at most the work since the last iteration.

Stop rules (TrainConfig.stop_on): 'gait' = every learner reached its gait (`stopping.GaitStop`;
a pass is confirmed at the next iteration, on fresh starts); 'return' = mean return of the last 100
episodes >= target; always: the step budget and the wall-clock cap. The exported policy (RUN/policy)
is, with stop_on='gait', the best eval's (population: of the best learner, see
`stopping.GaitStop.best_learner`); otherwise the last. The gait eval and the best policies it keeps
are `mjx_quad.train.run_eval`'s; the run directory's files (config, checkpoint restore, policy
export) are `mjx_quad.train.run_dir`'s.

Nothing lost: the run holds RUN/.lock (`run_lock`) for its whole life; a resume takes the newest
checkpoint that restores (`run_dir.restore`); a checkpoint or policy that fails to write is a
one-line error and the previous one stays (training goes on; at the stop the error ends the run);
pruning never removes the newest readable checkpoint; the divergence guard's restores are logged
(guard/* in metrics.jsonl, a console line) and stop the run once every learner has diverged.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import time
from typing import Any, Dict, Optional, Sequence, Union

import jax
import numpy as np

from mjx_quad.train import (background, checkpoint, compile_cache, distributed, guard as guard_lib, population,
                            run_dir, run_eval, run_header, run_lock, run_log, stopping, trainer as training)
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.config_json import configs_dict
from mjx_quad.train.run_dir import CKPT_SUBDIR, POLICY_SUBDIR, atomic_json, export_learner, restore, snapshot


def compiles_beside_init(multi_process: bool, resume: bool, num_devices: int) -> bool:
  """Whether the run compiles its iteration from the state's shapes (`jax.eval_shape`) in a thread
  beside init: a fresh run on one device, off the CPU backend (GPU train.py runs spent 5-6 s in
  init before the first iteration's compile began; on a CPU the two compiles would share the cores).
  Otherwise the first iteration compiles when it is first called."""
  return not (multi_process or resume or num_devices > 1) and jax.default_backend() != "cpu"


def run(env_config: EnvConfig, td3_config: TD3Config, train_config: TrainConfig, out_dir: str,
        resume: bool = False, max_time_s: Optional[float] = None, quiet: bool = False,
        devices: Union[str, int] = 1, members: Optional[Sequence[training.Member]] = None,
        export_all: bool = False, from_checkpoint: Optional[int] = None) -> Dict[str, Any]:
  """`_run` holding RUN/.lock (process 0 of a multi-host run); a second process is refused."""
  args = (env_config, td3_config, train_config, out_dir, resume, max_time_s, quiet, devices, members,
          export_all, from_checkpoint)
  if not distributed.is_main_process():
    return _run(*args)
  with run_lock.hold(out_dir, "train", say=lambda m: print(m, file=sys.stderr, flush=True)):
    return _run(*args)


def _run(env_config, td3_config, train_config, out_dir, resume, max_time_s, quiet, devices, members,
         export_all, from_checkpoint) -> Dict[str, Any]:
  """Trains until a stop rule fires (module docstring); returns a summary.

  devices: 'all' or N: data-parallel over the first N of jax.devices() (mjx_quad.train.distributed);
  1 = one device, unsharded. With several processes (multi-host) only process 0 prints and
  writes metrics, config and the policy; every process takes part in checkpoints.
  members: a population (training.Member per learner), vmapped in one jit on one device;
  export_all: also export every learner's best policy to RUN/members/m<i>/policy.
  """
  t_start = time.perf_counter()
  tc = train_config
  max_time_s = tc.max_time_s if max_time_s is None else max_time_s
  main_process = distributed.is_main_process()
  say = (lambda *a: None) if quiet or not main_process else (lambda *a: print(*a, flush=True))
  warn = (lambda *a: None) if not main_process else (lambda *a: print(*a, file=sys.stderr, flush=True))
  ckpt_dir = os.path.join(out_dir, CKPT_SUBDIR)
  configs = configs_dict(env_config, td3_config, train_config)
  if members:
    configs["members"] = population.members_to_json(members)
  if not resume and checkpoint.latest_step(ckpt_dir) is not None:
    raise checkpoint.CheckpointError(
        f"{out_dir!r} already holds checkpoints; continue with --resume {out_dir} or choose a new --out")
  if resume and not checkpoint.steps(ckpt_dir):  # before any compile
    raise checkpoint.CheckpointError(f"no checkpoint found in {ckpt_dir!r}")
  mesh = distributed.make_mesh(devices)  # devices and shard counts are checked before any write
  multi_process = jax.process_count() > 1
  if multi_process and tc.save_buffer:
    raise ValueError("save_buffer: a replay buffer split over several processes cannot be restored "
                     "(checkpoint.restore gathers arrays to the host); run with --save-buffer 0")
  trainer = training.Trainer(env_config, td3_config, tc, num_shards=mesh.size, members=members)
  if mesh.size > 1 or multi_process:
    distributed.shard(trainer, mesh)
  P = max(trainer.population, 1)
  os.makedirs(out_dir, exist_ok=True)
  if not resume and main_process:
    atomic_json(os.path.join(out_dir, "config.json"), configs)
  if resume and main_process:  # an export cut off between its two renames (a crash) left policy.old
    note = run_dir.recover_policy(os.path.join(out_dir, POLICY_SUBDIR))
    if note:
      warn(f"  {note}")

  budget = training.step_budget(tc, env_config)
  target = training.target_return(tc, env_config)
  steps_per_iter = tc.num_envs * tc.env_steps_per_iter
  for line in run_header.lines(env_config, tc, trainer, mesh, max_time_s, budget, target, out_dir):
    say(line)

  t0 = time.perf_counter()
  if multi_process and trainer.mixing:
    raise ValueError("--fault-balance / --curriculum run in one process (the fault mix is set from the host)")
  early = None  # the iteration's executable, compiled beside init (compiles_beside_init)
  if compiles_beside_init(multi_process, resume, mesh.size):
    early = background.Background(trainer.compile_iteration, trainer.state_shapes())
  try:
    if multi_process:  # a global (replicated) key, the same on every process
      ts = trainer.init(distributed.put(jax.random.PRNGKey(tc.seed), distributed.replicated(mesh)))
    else:
      ts = trainer.initial_state()
    readable = None  # the newest checkpoint known to restore: never pruned
    if resume:
      ts, meta = restore(trainer, ts, ckpt_dir, configs, say, from_step=from_checkpoint, warn=warn)
      readable = meta["step"]
    jax.block_until_ready(ts)
  except BaseException:  # an error or Ctrl-C in init leaves no compile running behind it
    if early is not None:
      early.join()
    raise
  init_s = time.perf_counter() - t0

  log = run_log.RunLog(out_dir, enabled=main_process)
  gait = stopping.GaitStop(P, tc.gait_success, tc.gait_consecutive, confirm_soon=tc.stop_on == "gait")
  best_exports = tc.stop_on == "gait"
  best = run_eval.Best()  # each learner's best eval's policy, and the learner whose best is in RUN/policy

  def export_policy(reason: str):
    it = run_eval.iteration_of(ts)
    extra = {"checkpoint": {"iteration": it, "env_steps": it * steps_per_iter, "reason": reason}}
    export_learner(os.path.join(out_dir, POLICY_SUBDIR), trainer, snapshot(trainer, ts, 0), 0, extra)

  def save(reason: str, final: bool = False):
    """Checkpoint + policy; a failed write is one line (the previous ones stay), raised if `final`."""
    nonlocal readable
    it = run_eval.iteration_of(ts)
    meta = {"configs": {k: configs[k] for k in ("env", "td3")}, "train": configs["train"],
            "iteration": it, "env_steps": it * steps_per_iter, "reason": reason,
            "wall_s": time.perf_counter() - t_start, "buffer_shards": trainer.num_shards}
    if trainer.mixing:
      w, sc = trainer.fault_mix_of(ts)
      meta["fault_mix"] = {"weights": w.tolist(), "onset_scale": sc.tolist()}
    tree = trainer.checkpoint_tree(ts)
    # one process: host copies (restorable on any device count); several: global arrays, which
    # orbax writes cooperatively (every process calls save)
    try:
      path, readable = run_dir.save_checkpoint(ckpt_dir, it, tree if multi_process else jax.device_get(tree),
                                               meta, tc.keep_checkpoints, readable, verify=not multi_process)
      if main_process and not (best_exports and any(b is not None for b in gait.best)):
        export_policy(reason)  # no eval yet (or stop_on != gait): the current policy
    except checkpoint.CheckpointError as e:
      if final:
        raise
      warn(f"error: {e}; the newest readable checkpoint stays "
           f"{'none' if readable is None else checkpoint.step_path(ckpt_dir, readable)}; training goes on")
      return None
    return path

  # the gait eval compiles in a thread beside the first iteration's compile, in runs bounded by time
  # alone that last past their first eval (a step budget may end a run before it: compiled lazily
  # then; one process only: several would each compile, and must agree on when); the first eval
  # waits for it. On the CPU backend ('auto') it is compiled lazily: there the two compiles share the
  # cores, and the first eval came 22-30 s later than lazily (TrainConfig.eval_compile_ahead)
  ahead = not multi_process and not budget and (tc.eval_every_steps or tc.eval_every_s < (max_time_s or math.inf)) and (
      tc.eval_compile_ahead == "on" or (tc.eval_compile_ahead == "auto" and jax.default_backend() != "cpu"))
  warmup = [background.Background(trainer.compile_evaluation, trainer.evaluation_spec(ts))] if ahead else []

  stop_reason = None
  interrupted = []

  def on_signal(signum, _frame):
    if interrupted:  # second signal: give up at once
      raise KeyboardInterrupt
    interrupted.append(signal.Signals(signum).name)

  prev_handlers = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
  restores_seen: list = []  # the divergence guard's restore counts at the last log
  compile_s = None
  it = run_eval.iteration_of(ts)
  last_log_t = last_eval_t = last_log_it = None
  last_ckpt_t = time.perf_counter()
  last_rec: Dict[str, Any] = {}
  step = trainer.iteration
  try:
    if early is not None:
      step = early.wait()
    while True:
      t_it = time.perf_counter()
      ts, m = step(ts)
      it += 1
      if compile_s is None:
        jax.block_until_ready(m)
        # the first iteration's compile and run: from init's start where it compiled beside init
        compile_s = time.perf_counter() - (t_it if early is None else t0)
        cache = compile_cache.current()
        say(f"  init {init_s:.1f}s, first iteration (compile + run) {compile_s:.1f}s"
            + (" (its compile beside init)" if early is not None else "") + "; "
            + (f"compile cache {cache}" if cache else "compile cache off")
            + (f", Warp kernels in {compile_cache.warp_dir() or '~/.cache/warp'}"
               if env_config.impl == "warp" else ""))
        last_log_t = last_eval_t = time.perf_counter()
        last_log_it = it
      now = time.perf_counter()
      env_steps = it * steps_per_iter
      done_budget = bool(budget) and env_steps >= budget
      timed_out = max_time_s is not None and now - t_start >= max_time_s
      if tc.eval_every_steps:  # after each iteration that crosses a multiple of it
        eval_due = env_steps // tc.eval_every_steps > (env_steps - steps_per_iter) // tc.eval_every_steps
      else:
        eval_due = now - last_eval_t >= tc.eval_every_s
      flags = {"log": now - last_log_t >= tc.log_every_s, "ckpt": now - last_ckpt_t >= tc.checkpoint_every_s,
               "eval": eval_due or gait.confirm_next, "timed_out": timed_out, "interrupted": bool(interrupted)}
      if multi_process:  # every process must take the same branches: saves are collective
        flags = distributed.agree(flags, any_of=("interrupted",))
      intr = list(interrupted) or (["signal on another process"] if flags["interrupted"] else [])
      if flags["eval"]:
        if warmup:
          warmup[0].wait()
          warmup.clear()  # after the join: a Ctrl-C inside it leaves the thread to `finally`
        ts, eval_rec = run_eval.evaluate(  # a confirming eval: fresh starts
            trainer, ts, gait, best, env_config=env_config, tc=tc, actor_avg=td3_config.actor_avg,
            out_dir=out_dir, wall_s=now - t_start, env_steps=env_steps, starts=it if gait.confirm_next else 0,
            export_best=main_process and best_exports, export_all=export_all, warn=warn)
        log.write(eval_rec)
        say(run_eval.line(eval_rec))
        last_eval_t = time.perf_counter()
        if tc.stop_on == "gait" and gait.all_reached:
          stop_reason = "gait reached" + (" by every learner" if trainer.population else "")
      if flags["log"] or done_budget or flags["timed_out"] or intr or stop_reason:
        m = jax.device_get(m)
        now = time.perf_counter()
        rate = (it - last_log_it) * steps_per_iter / max(now - last_log_t, 1e-9)
        rec = run_log.host_record(m)
        rec.update(iteration=it, env_steps=env_steps, env_steps_per_s=rate, wall_s=now - t_start,
                   compile_s=compile_s, **run_log.device_memory())
        log.write(rec)
        say(run_log.line(rec))
        last_rec, last_log_t, last_log_it = rec, now, it
        recent = np.asarray(rec["recent_return"], np.float64)
        count = np.asarray(jax.device_get(ts.recent_count))
        if tc.stop_on == "return" and np.all(count >= training.RECENT) and np.all(recent >= target):
          stop_reason = f"target return {target:g} reached ({np.min(recent):.2f})"
        note, diverged, restores_seen = guard_lib.report(rec, restores_seen, tc.max_restores)
        if note:
          warn(note)
        stop_reason = diverged or stop_reason
      if done_budget and stop_reason is None:
        stop_reason = f"step budget {budget:,d} reached"
      if flags["timed_out"] and stop_reason is None:
        stop_reason = f"max time {max_time_s:g}s reached"
      if intr and stop_reason is None:
        stop_reason = f"interrupted ({intr[0]}): saved"
      if stop_reason:
        break
      if flags["ckpt"]:
        save("periodic")
        last_ckpt_t = time.perf_counter()
  except KeyboardInterrupt:
    stop_reason = "interrupted (Ctrl-C)"
  finally:
    for s, h in prev_handlers.items():
      signal.signal(s, h)
    if stop_reason is None:  # an exception: still keep what we have, then re-raise
      stop_reason = "error"
    try:
      path = save(stop_reason, final=True)
      (warn if stop_reason.startswith("diverged") else say)(
          f"  stopped: {stop_reason}; checkpoint {path}; policy {os.path.join(out_dir, POLICY_SUBDIR)}")
    finally:
      log.close()
      for w in warmup:  # no eval came: let its compile end before the process may
        w.join()
  wall_s = time.perf_counter() - t_start
  result = population.results(trainer, gait, configs, wall_s, stop_reason)
  if main_process:
    atomic_json(os.path.join(out_dir, "sweep.json" if trainer.population else "result.json"), result)
    if trainer.population:
      say(population.table(result))
  return {"stop_reason": stop_reason, "iterations": it, "env_steps": it * steps_per_iter,
          "episodes": np.asarray(jax.device_get(ts.episodes)).tolist(), "wall_s": wall_s,
          "compile_s": compile_s, "last": last_rec, "trainer": trainer, "state": ts, "result": result}
