"""The host loop around the jitted iteration: log, checkpoint, export, stop.

Nothing here runs per environment step: the loop dispatches `Trainer.iteration`
and syncs with the device only when it logs (every `log_every_s` seconds),
checkpoints (every `checkpoint_every_s`), or stops. Ctrl-C (SIGINT) and SIGTERM
save a checkpoint and the policy before exiting, so an interruption loses at
most the work since the last iteration.
"""
from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from typing import Any, Dict, Optional, Union

import jax
import numpy as np

from mjx_quad import checkpoint, distributed, export, training
from mjx_quad.config import (EnvConfig, TD3Config, TrainConfig, env_config_from_dict,
                             td3_config_from_dict, train_config_from_dict)

CKPT_SUBDIR = "checkpoints"
POLICY_SUBDIR = "policy"


class _Stop(Exception):
  pass


def _format_line(rec: Dict[str, Any]) -> str:
  terms = " ".join(f"{k[7:]}={rec[k]:+.4f}" for k in sorted(rec) if k.startswith("reward/")
                   and k != "reward/total")
  ret = rec.get("recent_return")
  ret_s = "   n/a" if ret is None or (isinstance(ret, float) and math.isnan(ret)) else f"{ret:7.2f}"
  return (f"[{rec['wall_s']:7.1f}s] steps {rec['env_steps']:>11,d} | ep {rec['episodes']:>8,d} | "
          f"{rec['env_steps_per_s']:>9,.0f} st/s | return(100) {ret_s} | fall {rec['fall_rate']:.4f} | "
          f"v {rec['speed']:+.3f} | closs {rec.get('td3/critic_loss', 0):.3g} | {terms}")


def _device_memory() -> Dict[str, float]:
  """Peak/current device memory in GiB where the backend reports it (GPU), else nothing."""
  try:
    stats = jax.devices()[0].memory_stats() or {}
  except Exception:  # CPU backends may not implement it
    return {}
  out = {}
  for k in ("peak_bytes_in_use", "bytes_in_use"):
    if k in stats:
      out["mem/" + k.replace("_bytes", "").replace("bytes_", "") + "_gib"] = stats[k] / 2**30
  return out


def load_run_configs(run_dir: str):
  """(EnvConfig, TD3Config, TrainConfig) saved in RUN_DIR/config.json."""
  path = os.path.join(run_dir, "config.json")
  if not os.path.isfile(path):
    raise checkpoint.CheckpointError(f"{run_dir!r} is not a training run directory (no config.json)")
  try:
    with open(path) as f:
      d = json.load(f)
    return (env_config_from_dict(d["env"]), td3_config_from_dict(d["td3"]),
            train_config_from_dict(d["train"]))
  except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
    raise checkpoint.CheckpointError(f"corrupt config.json in {run_dir!r}: {e}") from None


def _atomic_json(path: str, obj) -> None:
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump(obj, f, indent=1)
  os.replace(tmp, path)


def run(env_config: EnvConfig, td3_config: TD3Config, train_config: TrainConfig, out_dir: str,
        resume: bool = False, max_time_s: Optional[float] = None, quiet: bool = False,
        devices: Union[str, int] = 1) -> Dict[str, Any]:
  """Trains until the step budget, the target return or max_time_s; returns a summary.

  devices: 'all' or N: data-parallel over the first N of jax.devices() (mjx_quad.distributed);
  1 = one device, unsharded. With several processes (multi-host) only process 0 prints and
  writes metrics, config and the policy; every process takes part in checkpoints.
  """
  t_start = time.time()
  main_process = distributed.is_main_process()
  say = (lambda *a: None) if quiet or not main_process else (lambda *a: print(*a, flush=True))
  ckpt_dir = os.path.join(out_dir, CKPT_SUBDIR)
  configs = training.configs_dict(env_config, td3_config, train_config)
  if not resume and checkpoint.latest_step(ckpt_dir) is not None:
    raise checkpoint.CheckpointError(
        f"{out_dir!r} already holds checkpoints; continue with --resume {out_dir} or choose a new --out")
  # devices and shard counts are checked before anything is written
  mesh = distributed.make_mesh(devices)
  multi_process = jax.process_count() > 1
  if multi_process and train_config.save_buffer:
    raise ValueError("save_buffer: a replay buffer split over several processes cannot be restored "
                     "(checkpoint.restore gathers arrays to the host); run with --save-buffer 0")
  trainer = training.Trainer(env_config, td3_config, train_config, num_shards=mesh.size)
  if mesh.size > 1 or multi_process:
    distributed.shard(trainer, mesh)
  os.makedirs(out_dir, exist_ok=True)
  if not resume and main_process:
    _atomic_json(os.path.join(out_dir, "config.json"), configs)

  tc = train_config
  budget = training.step_budget(tc, env_config)
  target = training.target_return(tc, env_config)
  steps_per_iter = tc.num_envs * tc.env_steps_per_iter
  say(f"mjx_quad: {tc.num_envs} robots on {jax.devices()[0].device_kind} ({jax.default_backend()}), "
      f"fault '{env_config.fault}', reward '{env_config.reward}', obs {trainer.obs_size}, "
      f"substeps {trainer.base_env.substeps}")
  say(f"  replay buffer {tc.buffer_size:,d} transitions = {trainer.buffer_bytes() / 2**20:,.1f} MiB on device; "
      f"{steps_per_iter:,d} env steps + {tc.updates_per_iter} updates x {tc.batch_size} per iteration")
  say(f"  budget {budget:,d} env steps; stop at mean return(100) >= {target:g}; out {out_dir}")
  say(f"  devices: {distributed.describe(mesh)}"
      + (f"; {tc.num_envs // mesh.size} robots, {tc.buffer_size // mesh.size:,d} buffer rows and "
         f"{tc.batch_size // mesh.size} samples per update on each" if mesh.size > 1 else ""))

  key = jax.random.PRNGKey(tc.seed)
  if multi_process:  # a global (replicated) key, the same on every process
    key = distributed.put(key, distributed.replicated(mesh))
  t0 = time.time()
  ts = trainer.init(key)
  if resume:
    expect = {"configs": {k: configs[k] for k in ("env", "td3")}}
    if tc.save_buffer:  # the buffer's leading axis is its shard (device) count
      expect["buffer_shards"] = trainer.num_shards
    try:
      tree, meta, step = checkpoint.restore(ckpt_dir, trainer.checkpoint_tree(ts), expect=expect)
    except checkpoint.CheckpointError as e:
      if "'buffer_shards'" not in str(e):
        raise
      if "(saved None, now 1)" not in str(e):
        raise checkpoint.CheckpointError(
            f"{e}: a saved replay buffer holds one ring per device of the run that saved it; "
            f"resume with --devices set to the saved count") from None
      # saved before the count was recorded: single-device runs, one ring
      del expect["buffer_shards"]
      tree, meta, step = checkpoint.restore(ckpt_dir, trainer.checkpoint_tree(ts), expect=expect)
    ts = trainer.from_checkpoint_tree(ts, tree)
    if getattr(trainer, "state_shardings", None) is not None:  # restored leaves -> mesh placement
      ts = distributed.put(ts, trainer.state_shardings)
    # fresh robots and noise for the resumed run, drawn from the restored RNG
    fresh = trainer.init(jax.random.fold_in(ts.rng, int(ts.iteration)))
    ts = ts.replace(env_state=fresh.env_state, noise=fresh.noise)
    say(f"  resumed from {ckpt_dir}/{step} (iteration {int(ts.iteration)}, "
        f"{int(ts.iteration) * steps_per_iter:,d} env steps)")
  jax.block_until_ready(ts)
  init_s = time.time() - t0

  metrics_path = os.path.join(out_dir, "metrics.jsonl")
  metrics_file = open(metrics_path if main_process else os.devnull, "a")
  try:
    from tensorboardX import SummaryWriter
    tb = SummaryWriter(os.path.join(out_dir, "tb")) if main_process else None
  except ImportError:  # optional
    tb = None

  def save(reason: str):
    it = int(jax.device_get(ts.iteration))
    meta = {"configs": {k: configs[k] for k in ("env", "td3")}, "train": configs["train"],
            "iteration": it, "env_steps": it * steps_per_iter, "reason": reason,
            "wall_s": time.time() - t_start, "buffer_shards": trainer.num_shards}
    tree = trainer.checkpoint_tree(ts)
    # one process: host copies (restorable on any device count); several: global arrays, which
    # orbax writes cooperatively (every process calls save)
    path = checkpoint.save(ckpt_dir, it, tree if multi_process else jax.device_get(tree), meta,
                           keep=tc.keep_checkpoints)
    if not main_process:
      return path
    export.save_policy(os.path.join(out_dir, POLICY_SUBDIR), jax.device_get(ts.agent.actor_params),
                       env=trainer.base_env, obs_stats=jax.device_get(ts.obs_stats) if tc.normalize_obs else None,
                       train_config=tc, td3_config=td3_config,
                       extra={"checkpoint": {"iteration": it, "env_steps": it * steps_per_iter}})
    return path

  stop_reason = None
  interrupted = []

  def on_signal(signum, _frame):
    if interrupted:  # second signal: give up at once
      raise KeyboardInterrupt
    interrupted.append(signal.Signals(signum).name)

  prev_handlers = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
  compile_s = None
  first_iter = int(ts.iteration)
  it = first_iter
  last_log_t, last_log_it = None, it
  last_ckpt_t = time.time()
  last_rec: Dict[str, Any] = {}
  try:
    while True:
      t_it = time.time()
      ts, m = trainer.iteration(ts)
      it += 1
      if compile_s is None:
        jax.block_until_ready(m)
        compile_s = time.time() - t_it
        say(f"  init {init_s:.1f}s, first iteration (compile + run) {compile_s:.1f}s")
        last_log_t, last_log_it = time.time(), it
      now = time.time()
      env_steps = it * steps_per_iter
      done_budget = env_steps >= budget
      timed_out = max_time_s is not None and now - t_start >= max_time_s
      log_due = now - last_log_t >= tc.log_every_s
      ckpt_due = now - last_ckpt_t >= tc.checkpoint_every_s
      intr = list(interrupted)  # one snapshot per iteration (the handler may append any time)
      if multi_process:  # every process must take the same branches: saves are collective
        agreed = distributed.agree({"log": log_due, "ckpt": ckpt_due, "timed_out": timed_out,
                                    "interrupted": bool(intr)}, any_of=("interrupted",))
        log_due, ckpt_due, timed_out = agreed["log"], agreed["ckpt"], agreed["timed_out"]
        if agreed["interrupted"] and not intr:
          intr = ["signal on another process"]
      if log_due or done_budget or timed_out or intr:
        m = jax.device_get(m)
        now = time.time()
        rate = (it - last_log_it) * steps_per_iter / max(now - last_log_t, 1e-9)
        rec = {k: (float(v) if np.ndim(v) == 0 else np.asarray(v).tolist()) for k, v in m.items()}
        rec.update(iteration=it, env_steps=env_steps, episodes=int(m["episodes"]),
                   env_steps_per_s=rate, wall_s=now - t_start, compile_s=compile_s,
                   **_device_memory())
        metrics_file.write(json.dumps(rec) + "\n")
        metrics_file.flush()
        if tb is not None:
          for k, v in rec.items():
            if isinstance(v, float) and math.isfinite(v):
              tb.add_scalar(k, v, env_steps)
        say(_format_line(rec))
        last_rec = rec
        last_log_t, last_log_it = now, it
        recent_count = int(jax.device_get(ts.recent_count))
        if recent_count >= training.RECENT and rec["recent_return"] >= target:
          stop_reason = f"target return {target:g} reached ({rec['recent_return']:.2f})"
      if done_budget and stop_reason is None:
        stop_reason = f"step budget {budget:,d} reached"
      if timed_out and stop_reason is None:
        stop_reason = f"max time {max_time_s:g}s reached"
      if intr and stop_reason is None:
        stop_reason = f"interrupted ({intr[0]}): saved"
      if stop_reason:
        break
      if ckpt_due:
        save("periodic")
        last_ckpt_t = time.time()
  except KeyboardInterrupt:
    stop_reason = "interrupted (Ctrl-C)"
  finally:
    for s, h in prev_handlers.items():
      signal.signal(s, h)
    if stop_reason is None:  # an exception: still keep what we have, then re-raise
      stop_reason = "error"
    try:
      path = save(stop_reason)
      say(f"  stopped: {stop_reason}; checkpoint {path}; policy {os.path.join(out_dir, POLICY_SUBDIR)}")
    finally:
      metrics_file.close()
      if tb is not None:
        tb.close()
  summary = {"stop_reason": stop_reason, "iterations": it, "env_steps": it * steps_per_iter,
             "episodes": int(jax.device_get(ts.episodes)), "wall_s": time.time() - t_start,
             "compile_s": compile_s, "last": last_rec, "trainer": trainer, "state": ts}
  return summary
