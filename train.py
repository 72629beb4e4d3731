#!/usr/bin/env python
"""Train a fault-tolerant quadruped gait with TD3 on MJX-batched robots.

  python train.py --num-envs 2048                       # the seed scenario, FR_knee free-swinging
  python train.py --preset seed                          # the paper's Table 1 recipe
  python train.py --fault random --out runs/random       # faults of any joint, drawn per robot
  python train.py --sweep "tau=0.005,0.05;gamma=0.97,0.99" --seeds 3   # 12 learners in one jit
  python train.py --resume runs/random                   # continue from the latest checkpoint

Recipes (--preset, mjx_quad/train/presets.py): 'fast' (default) is a FastTD3-style recipe (large
batches, many updates per step, fast target updates, per-robot noise scales, a fall penalty) on
the track reward (the seed reward's terms, speed weight K1 = 5, the movement incentive paid on
the path x = v_target*t, sway term -5) with the path error observed and no fault flags; on a GPU
with a 1-cm / 2-cm path kernel (an H200 met the gait in 70 s, 6 / 5 mm from the healthy path),
CPU-sized with a 5-cm kernel in x and an averaged actor as the policy; its GPU sweeps are
benchmarks/gpu/train_and_eval.sh; 'seed' is the paper's Table 1 exactly (actor lr 4e-4, critic lr 2e-3,
tau 0.001, target-noise clip 0.5, OU noise, 400 steps per 10 s episode, 25 N*m, +-45 deg,
20,000 episodes, the seed reward); 'precise' is 'fast' trained on past the gait to --max-time
(330 s on a GPU) keeping the walking policy closest to the healthy path.
Explicit flags override the preset; the [default: ...] values shown below
are the dataclass defaults under the preset. Without a GPU the preset shrinks to a CPU-sized run.

A run stops (--stop-on gait, the default) when the deterministic policy walks: success
(no fall in 10 s, mean speed within 20 % of the target) >= 95 % on the healthy and the faulty
robot in two gait evals in a row (--gait-consecutive), each on its own starts: once an eval passes,
the confirming one runs at the next iteration, not a whole --eval-every later (a failed one goes
back to the period); or at --max-time / the step budget.
RUN/policy is the best eval's policy (worst-case success, then mean success, then the faulty
robot's COM deviation from the healthy one); the run ends by evaluating it on seed-sim and
seed-onset.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

from mjx_quad.train import presets
from mjx_quad.config import EnvConfig, FaultConfig, TD3Config, TrainConfig
from mjx_quad.train.flags import BOOL_FIELDS, FLAGS, RESUMABLE, _pos_int


def _shown(v):
  """A default as --help shows it: booleans as the 0/1 the flags take."""
  from mjx_quad.config import DR_PRESETS, DRConfig
  if isinstance(v, DRConfig):
    return next((k for k, d in DR_PRESETS.items() if d == v), "custom")
  return int(v) if isinstance(v, bool) else v


def build_parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  defaults = {"env": EnvConfig(), "td3": TD3Config(), "train": TrainConfig(), "fault": FaultConfig()}
  fast = presets.overrides(presets.DEFAULT, has_gpu=True)
  cpu = presets.overrides(presets.DEFAULT, has_gpu=False)
  for flag, group, field, typ, help_ in FLAGS:
    d = _shown(getattr(defaults[group], field))
    shown = f"{d}"
    if field in fast.get(group, {}) or field in cpu.get(group, {}):
      on_gpu, on_cpu = (_shown(o.get(group, {}).get(field, d)) for o in (fast, cpu))
      shown = f"{on_gpu} under --preset {presets.DEFAULT} on a GPU, {on_cpu} on a CPU; dataclass default {d}"
    p.add_argument(flag, dest=field, type=typ, default=None, metavar=field.upper(),
                   help=f"{help_} [default: {shown}]")
  p.add_argument("--preset", default=presets.DEFAULT, choices=sorted(presets.PRESETS),
                 help="training recipe: fast (FastTD3-style, the default) | seed (the paper's Table 1) | "
                      "precise (fast + the track reward tuned for the seed's COM figures) | onboard (fast "
                      "on a robot's own sensors under domain randomization, for a real robot) "
                      f"[default: {presets.DEFAULT}]")
  p.add_argument("--population", type=_pos_int, default=None, metavar="P",
                 help="train P learners (seeds --seed .. --seed+P-1) in one jit on one device")
  p.add_argument("--sweep", default=None, metavar="SPEC",
                 help="a population over hyperparameters: 'tau=0.005,0.05;gamma=0.97,0.99' (grid) or a "
                      "JSON file ({'grid': {...}, 'seeds': 3} or {'members': [{...}, ...]}); fields: "
                      "actor_lr critic_lr gamma tau target_noise target_noise_clip expl_sigma ou_theta "
                      "sigma_min sigma_max fall_penalty speed_weight (K1) lateral_weight (K2) sway_weight (K5) offset_weight (K6) "
                      "track_sigma lateral_sigma (the track kernel's widths, m; lateral_sigma 0 = x only). Writes RUN/sweep.json and prints the ranking")
  p.add_argument("--seeds", type=_pos_int, default=1, metavar="N", help="seeds per --sweep configuration [1]")
  p.add_argument("--export-all", action="store_true",
                 help="population: also export every learner's best policy to RUN/members/m<i>/policy")
  p.add_argument("--final-eval", type=int, default=1, metavar="0|1",
                 help="1: evaluate the exported policy on seed-sim and seed-onset at the end [1]")
  p.add_argument("--out", default=None, help="run directory (metrics.jsonl, tb/, checkpoints/, policy/) "
                 "[default: runs/<fault>-<time>]")
  p.add_argument("--resume", default=None, metavar="DIR",
                 help="continue the run in DIR from its latest checkpoint (its saved configs are used; "
                 "only --total-steps/--max-episodes/--target-return/--max-time, --devices and the "
                 "logging/checkpoint intervals may change). It takes the newest checkpoint that restores "
                 "completely: each newer one is skipped with a line saying why and kept, intact, in "
                 "DIR/skipped_checkpoints. One process per run directory (a lock on DIR/.lock)")
  p.add_argument("--from-checkpoint", type=int, default=None, metavar="STEP",
                 help="with --resume: continue from checkpoint STEP (DIR/checkpoints/STEP); newer ones are "
                 "kept in DIR/skipped_checkpoints")
  p.add_argument("--devices", default="1", metavar="all|N",
                 help="data-parallel training over 'all' devices or the first N (robots, replay buffer "
                 "and minibatch split evenly: --num-envs, --buffer-size and --batch-size must divide by "
                 "N); allowed with --resume [default: 1]")
  p.add_argument("--compile-cache", default=None, metavar="DIR|none",
                 help="persistent XLA compilation cache: a later run of the same configuration loads "
                 "its compiled functions instead of compiling them again (with --impl warp also MuJoCo Warp's "
                 "kernels, in DIR/warp, unless $WARP_CACHE_PATH is set); 'none' = off "
                 "[$JAX_COMPILATION_CACHE_DIR if set, else ~/.cache/mjx_quad/jax]")
  p.add_argument("--quiet", action="store_true", help="no progress lines")
  return p


def configs_from_args(args, has_gpu: bool):
  """Dataclass defaults < the preset (CPU-sized without a GPU) < explicit flags."""
  values = {"env": {}, "td3": {}, "train": {}, "fault": {}}
  values.update(presets.overrides(getattr(args, "preset", presets.DEFAULT), has_gpu))
  values.setdefault("fault", {})
  for flag, group, field, _, _ in FLAGS:
    v = getattr(args, field)
    if v is not None:
      if field in BOOL_FIELDS:
        v = bool(v)
      values[group][field] = v
  env_kw = values["env"]
  if values["fault"]:
    env_kw["fault_sampler"] = FaultConfig(**values["fault"])
  env = _without_inert_terms(args, EnvConfig(**env_kw))
  return env, TD3Config(**values["td3"]), TrainConfig(**values["train"]), values


def _without_inert_terms(args, env: EnvConfig) -> EnvConfig:
  """Reward fields whose term env's reward lacks (hparams.inert_env_fields: the track reward's
  kernel, sway and offset terms under 'seed'): a typed value that would act is an error (it would
  be ignored); a preset's (`fast`'s track kernel and sway term) is reset with the reward it was
  set for."""
  from mjx_quad.agent import hparams
  inert = {}
  for field, term in hparams.inert_env_fields(env).items():
    typed, default = getattr(args, field), getattr(EnvConfig, field)
    if typed is not None and typed != default:
      raise ValueError(f"--{field.replace('_', '-')} {typed!r} has no effect under reward {env.reward!r} "
                       f"(it acts on the term {term}, which that reward lacks; --reward track has it)")
    inert[field] = default
  return dataclasses.replace(env, **inert)


CUDA_INSTALL = 'pip install -e ".[cuda]"'


def cpu_jax_on_a_gpu_machine(backend: str, which=None, run=None):
  """A one-line warning when nvidia-smi sees a GPU but JAX runs on the CPU (its CPU build is
  installed), else None: the run would quietly train CPU-sized."""
  import shutil
  import subprocess
  which, run = which or shutil.which, run or subprocess.run
  if backend != "cpu" or not which("nvidia-smi"):
    return None
  try:
    p = run(["nvidia-smi", "-L"], capture_output=True, text=True, timeout=20)
  except (OSError, subprocess.SubprocessError):
    return None
  if p.returncode != 0 or "GPU" not in (p.stdout or ""):
    return None
  return (f"warning: nvidia-smi sees a GPU but JAX has only the CPU backend, so this run trains "
          f"CPU-sized; install JAX's CUDA 12 build: {CUDA_INSTALL}")


def _several_processes() -> bool:
  """Launched as one of several processes (multi-host: mjx_quad.train.distributed), read from the
  launcher's environment without importing jax."""
  e = os.environ
  return any(e.get(k, "1").isdigit() and int(e.get(k, "1")) > 1
             for k in ("JAX_NUM_PROCESSES", "SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE"))


def main(argv=None) -> int:
  """train.py, holding the run directory's lock (mjx_quad.train.run_lock) until it returns."""
  from mjx_quad.train import run_lock
  return run_lock.run_holding(_main, argv)


def _main(argv, held) -> int:
  args = build_parser().parse_args(argv)
  from mjx_quad.train import run_lock
  if args.from_checkpoint is not None and (not args.resume or args.from_checkpoint < 0):
    print(f"error: --from-checkpoint {args.from_checkpoint} needs --resume DIR and a step >= 0", file=sys.stderr)
    return 2
  # one process per run directory, for the whole life of train.py: taken before jax is imported
  # (2 s on a busy CPU), so that a second process is refused at once; several processes of one
  # multi-host run lock it from process 0 only (runner.run)
  locked = args.resume or args.out
  if locked and not _several_processes():
    try:
      run_lock.acquire(locked, "train", say=lambda m: print(m, file=sys.stderr))
      held.append(locked)
    except (run_lock.RunLocked, OSError) as e:
      print(f"error: {e}", file=sys.stderr)
      return 2
  from mjx_quad.train import distributed
  distributed.maybe_initialize_distributed()  # multi-host launches only; before any jax call
  import jax
  from mjx_quad.train import checkpoint, compile_cache, final_eval, run_dir, runner
  from mjx_quad.sim import faults
  has_gpu = jax.default_backend() == "gpu"
  warning = cpu_jax_on_a_gpu_machine(jax.default_backend())
  if warning:
    print(warning, file=sys.stderr)
  try:
    compile_cache.enable(args.compile_cache, say=lambda m: print(m, file=sys.stderr))
    if args.resume:
      env_cfg, td3_cfg, train_cfg = run_dir.load_run_configs(args.resume)
      budget = {f: getattr(args, f) for f in RESUMABLE if getattr(args, f) is not None}
      given = [flag for flag, _, field, _, _ in FLAGS if getattr(args, field) is not None
               and field not in budget]
      if given:
        print(f"error: --resume uses the run's saved configuration; drop {', '.join(given)}", file=sys.stderr)
        return 2
      train_cfg = dataclasses.replace(train_cfg, **budget)
      out = args.resume
      if args.population or args.sweep:
        print("error: --resume uses the run's saved population; drop --population/--sweep", file=sys.stderr)
        return 2
      members = run_dir.load_run_members(args.resume)
    else:
      env_cfg, td3_cfg, train_cfg, _ = configs_from_args(args, has_gpu)
      faults.parse_spec(env_cfg.fault)  # fail fast on a bad spec
      members = _members(args, train_cfg.seed)
      out = args.out or os.path.join(
          "runs", f"{env_cfg.fault.replace(':', '-').replace(',', '+')}-{time.strftime('%Y%m%d-%H%M%S')}")
    summary = runner.run(env_cfg, td3_cfg, train_cfg, out, resume=bool(args.resume),
                         quiet=args.quiet, devices=args.devices, members=members,
                         export_all=args.export_all, from_checkpoint=args.from_checkpoint)
    stop = summary["stop_reason"]
    if args.final_eval and not stop.startswith(("interrupted", "diverged")):
      final_eval.run(os.path.join(out, run_dir.POLICY_SUBDIR), out, quiet=args.quiet)
  except (ValueError, checkpoint.CheckpointError, FileNotFoundError, run_lock.RunLocked) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  return 130 if stop.startswith("interrupted") else 1 if stop.startswith("diverged") else 0


def _members(args, seed: int):
  from mjx_quad.train import population
  if args.sweep and args.population:
    raise ValueError("give --population (seeds of one configuration) or --sweep, not both")
  if args.sweep:
    return population.parse_sweep(args.sweep, seeds=args.seeds, base_seed=seed)
  if args.population and args.population > 1:
    return population.seeds_only(args.population, base_seed=seed)
  return None


if __name__ == "__main__":
  sys.exit(main())
