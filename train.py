#!/usr/bin/env python
"""Train a fault-tolerant quadruped gait with TD3 on MJX-batched robots.

  python train.py --num-envs 2048                       # the seed scenario, FR_knee free-swinging
  python train.py --preset seed                          # the paper's Table 1 recipe
  python train.py --fault random --out runs/random       # faults of any joint, drawn per robot
  python train.py --sweep "tau=0.005,0.05;gamma=0.97,0.99" --seeds 3   # 12 learners in one jit
  python train.py --resume runs/random                   # continue from the latest checkpoint

Recipes (--preset, mjx_quad/presets.py): 'fast' (default) is a FastTD3-style recipe (large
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
robot in two gait evals in a row (--gait-consecutive); or at --max-time / the step budget.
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

from mjx_quad import presets
from mjx_quad.config import EnvConfig, FaultConfig, TD3Config, TrainConfig



def _floats(n):
  def parse(s):
    try:
      v = tuple(float(x) for x in s.split(","))
    except ValueError:
      raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {s!r}")
    if len(v) != n:
      raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {s!r}")
    return v
  return parse


def _nonneg_int(s):
  try:
    v = int(float(s)) if "e" in s.lower() else int(s)
  except ValueError:
    raise argparse.ArgumentTypeError(f"expected an integer, got {s!r}")
  if v < 0:
    raise argparse.ArgumentTypeError(f"must be >= 0, got {s!r}")
  return v


def _pos_int(s):
  v = _nonneg_int(s)
  if v == 0:
    raise argparse.ArgumentTypeError(f"must be > 0, got {s!r}")
  return v


def _widths(s):
  try:
    v = tuple(int(x) for x in s.split(","))
  except ValueError:
    raise argparse.ArgumentTypeError(f"expected comma-separated layer widths, got {s!r}")
  if not v or min(v) <= 0:
    raise argparse.ArgumentTypeError(f"layer widths must be positive, got {s!r}")
  return v


# TrainConfig fields a --resume may change (budget and bookkeeping, not the learning problem).
RESUMABLE = ("total_steps", "max_episodes", "target_return", "log_every_s", "checkpoint_every_s",
             "keep_checkpoints", "max_time_s", "eval_every_s", "eval_every_steps")

# (flag, config, field, type, help). Defaults are shown from the dataclasses.
FLAGS = [
    # environment / scenario
    ("--fault", "env", "fault", str, "fault spec: none | random | FR_knee:free | FR_knee:free@0.2 | "
     "FR_knee:free@0..3 | RL_hip:locked@1.5,FR_knee:free (see mjx_quad/faults.py)"),
    ("--reward", "env", "reward", str, "reward variant: seed (the paper's) | matlab | track (seed reward, "
     "movement incentive paid on the reference path x = v_target*t; mjx_quad/rewards.py)"),
    ("--reward-weights", "env", "reward_weights", _floats(4), "K1,K2,K3,K4 of the seed reward"),
    ("--track-sigma", "env", "track_sigma", float, "--reward track: width of the path kernel, m"),
    ("--lateral-sigma", "env", "lateral_sigma", float, "--reward track: width of the path kernel in y, m "
     "(unset = the kernel sees x only)"),
    ("--sway-weight", "env", "sway_weight", float, "--reward track: K5 of its sway term K5*v_y^2 (0 = off)"),
    ("--offset-weight", "env", "offset_weight", float, "--reward track: K6 of its offset term K6*|y| (0 = off)"),
    ("--target-speed", "env", "target_speed", float, "v_target of r_v, m/s"),
    ("--nominal-height", "env", "nominal_height", float, "z_nom of r_Fs, m"),
    ("--fall-penalty", "env", "fall_penalty", float, "reward added on a fall (0 = seed reward exactly)"),
    ("--episode-steps", "env", "episode_steps", _pos_int, "maximum steps per episode (Table 1: 400 = 10 s)"),
    ("--control-dt", "env", "control_dt", float, "control period Ts, s"),
    ("--torque-limit", "env", "torque_limit", float, "torque limit, N*m (Table 1: 25)"),
    ("--joint-range-deg", "env", "action_range_deg", float, "joint control range around the standing pose, "
     "deg (Table 1: +-45)"),
    ("--control-mode", "env", "control_mode", str, "pd (action -> joint target, PD) | torque (action * limit)"),
    ("--kp", "env", "kp", float, "PD stiffness, N*m/rad"),
    ("--kd", "env", "kd", float, "PD damping, N*m*s/rad"),
    ("--impl", "env", "impl", str, "MJX implementation: jax | warp (MuJoCo Warp through MJX; needs warp-lang: "
     "pip install -e '.[warp]')"),
    ("--warp-worlds", "env", "warp_worlds", _pos_int, "--impl warp: the most robots in one batch (MuJoCo "
     "Warp's contact buffers are shared by a batch)"),
    ("--robot", "env", "robot", str, "robot spec JSON (mjx_quad/robot_spec.py; 'go2' = the vendored Unitree Go2, "
     "models/go2/go2.json); its gains and nominal height fill --kp/--kd/--torque-limit/--nominal-height "
     "left at their defaults (default: our robot, models/quadruped.xml)"),
    ("--observe-fault", "env", "observe_fault", int, "1: fault flags in the observation, 0: hidden"),
    ("--observe-path", "env", "observe_path", int, "1: the path error x - v_target*t in the observation "
     "(what --reward track pays for)"),
    ("--history", "env", "history", _nonneg_int, "H: append the base observation of the previous H "
     "control steps (fault inference from the robot's own sensing with --observe-fault 0)"),
    ("--random-healthy-prob", "fault", "healthy_prob", float, "'random' faults: share of healthy robots"),
    ("--random-locked-prob", "fault", "locked_prob", float, "'random' faults: share of locked (vs free) joints"),
    ("--random-onset", "fault", "onset_range_s", _floats(2), "'random' faults: onset range lo,hi in s"),
    ("--random-max-joints", "fault", "max_joints", _pos_int, "'random' faults: at most this many joints fail"),
    # TD3 (Table 1)
    ("--actor-lr", "td3", "actor_lr", float, "actor learning rate (Table 1: 0.0004)"),
    ("--critic-lr", "td3", "critic_lr", float, "critic learning rate (Table 1: 0.002)"),
    ("--tau", "td3", "tau", float, "soft update coefficient (Table 1: 0.001)"),
    ("--target-noise-clip", "td3", "target_noise_clip", float, "target policy noise clip c (Table 1: 0.5)"),
    ("--target-noise", "td3", "target_noise", float, "target policy noise std"),
    ("--gamma", "td3", "gamma", float, "discount"),
    ("--policy-delay", "td3", "policy_delay", _pos_int, "critic updates per actor update d"),
    ("--exploration", "td3", "exploration", str, "ou (the seed's) | gaussian | mixed (FastTD3 per-robot scales)"),
    ("--expl-sigma", "td3", "expl_sigma", float, "exploration noise scale"),
    ("--ou-theta", "td3", "ou_theta", float, "OU mean reversion per step"),
    ("--max-grad-norm", "td3", "max_grad_norm", float, "clip gradients to this global norm (default: off)"),
    ("--sigma-min", "td3", "sigma_min", float, "'mixed' exploration: smallest per-robot noise scale"),
    ("--sigma-max", "td3", "sigma_max", float, "'mixed' exploration: largest per-robot noise scale"),
    ("--actor-hidden", "td3", "actor_hidden", _widths, "actor hidden widths, e.g. 256,256"),
    ("--critic-hidden", "td3", "critic_hidden", _widths, "critic hidden widths, e.g. 512,512"),
    ("--critic-layer-norm", "td3", "critic_layer_norm", int, "1: LayerNorm in the critics' hidden layers"),
    ("--compute-dtype", "td3", "compute_dtype", str, "the networks' matmul dtype: float32 | bfloat16 "
     "(parameters and optimiser states stay float32)"),
    ("--actor-avg", "td3", "actor_avg", float, "policy averaging: EMA rate per actor step of the actor "
     "that is evaluated and exported (0: the online actor)"),
    ("--n-step", "td3", "n_step", _pos_int, "critic targets from n-step returns, cut at episode ends "
     "(1: TD3's one-step target)"),
    # training loop
    ("--num-envs", "train", "num_envs", _pos_int, f"robots in lockstep (default 2048 on GPU, "
     f"{presets.CPU[presets.DEFAULT]['num_envs']} without one)"),
    ("--env-steps-per-iter", "train", "env_steps_per_iter", _pos_int, "K: control steps per jitted iteration"),
    ("--updates-per-iter", "train", "updates_per_iter", _pos_int, "G: TD3 updates per jitted iteration"),
    ("--batch-size", "train", "batch_size", _pos_int, "minibatch size per update"),
    ("--buffer-size", "train", "buffer_size", _pos_int, "replay capacity, transitions"),
    ("--warmup-steps", "train", "warmup_steps", _nonneg_int, "env steps (all robots) of uniform random actions"),
    ("--max-episodes", "train", "max_episodes", _nonneg_int, "the seed's cap (Table 1: 20,000), counted as a "
     "STEP BUDGET of max_episodes x episode_steps env steps over all robots (thousands of robots finish "
     "20,000 short episodes in the first minute, long before they learn)"),
    ("--total-steps", "train", "total_steps", _nonneg_int, "env-step budget summed over robots; overrides "
     "--max-episodes when > 0"),
    ("--target-return", "train", "target_return", float, "stop when the mean return of the last 100 finished "
     "episodes reaches this (default: seed 20 of a possible 25; matlab 80. The paper's 400 cannot be "
     "reached under its reward: the only positive term gives at most 25 per episode)"),
    ("--normalize-obs", "train", "normalize_obs", int, "1: running mean/var observation normalisation"),
    ("--seed", "train", "seed", _nonneg_int, "random seed"),
    ("--log-every", "train", "log_every_s", float, "seconds between progress lines / metrics records"),
    ("--checkpoint-every", "train", "checkpoint_every_s", float, "seconds between checkpoints"),
    ("--keep-checkpoints", "train", "keep_checkpoints", _pos_int, "checkpoints kept"),
    ("--save-buffer", "train", "save_buffer", int, "1: include the replay buffer in checkpoints"),
    ("--stop-on", "train", "stop_on", str, "gait (gait eval success, see above) | return (--target-return) | "
     "none (budget / --max-time only)"),
    ("--eval-every", "train", "eval_every_s", float, "seconds between gait evals"),
    ("--eval-every-steps", "train", "eval_every_steps", _nonneg_int, "env steps per learner between gait evals "
     "instead of --eval-every (0 = by seconds): evals at the same training progress on any machine"),
    ("--eval-episodes", "train", "eval_episodes", _pos_int, "random starts per gait eval case"),
    ("--gait-success", "train", "gait_success", float, "gait stop: success rate needed on every case"),
    ("--gait-consecutive", "train", "gait_consecutive", _pos_int, "gait stop: evals in a row at that "
     "rate (a large value trains on to the time cap, exporting the best eval: success, then the COM path)"),
    ("--max-time", "train", "max_time_s", float, "stop (and save) after this many seconds of wall-clock"),
    ("--fault-balance", "train", "fault_balance", float, "'random' faults: balanced sampling B in [0, 1]: "
     "a share B of the faulty robots drawn in proportion to each condition's failure rate in the "
     "latest gait eval (mjx_quad/fault_mix.py; 0 = off)"),
    ("--eval-compile-ahead", "train", "eval_compile_ahead", str, "auto | on | off: compile the gait eval in a "
     "thread beside the first iteration (runs bounded by time alone; auto: on except on a CPU backend, "
     "where it delayed the first eval by 22-30 s on 2 cores)"),
    ("--curriculum", "train", "curriculum", int, "'random' faults, 1: the fault share (from a half) and the "
     "onset range (from the episode start) grow with the gait eval's success"),
]
BOOL_FIELDS = ("observe_fault", "observe_path", "normalize_obs", "save_buffer", "critic_layer_norm", "curriculum")


def _shown(v):
  """A default as --help shows it: booleans as the 0/1 the flags take."""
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
                      "precise (fast + the track reward tuned for the seed's COM figures) "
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
                 "logging/checkpoint intervals may change)")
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
  from mjx_quad import hparams
  inert = {}
  for field, term in hparams.inert_env_fields(env).items():
    typed, default = getattr(args, field), getattr(EnvConfig, field)
    if typed is not None and typed != default:
      raise ValueError(f"--{field.replace('_', '-')} {typed!r} has no effect under reward {env.reward!r} "
                       f"(it acts on the term {term}, which that reward lacks; --reward track has it)")
    inert[field] = default
  return dataclasses.replace(env, **inert)


def main(argv=None) -> int:
  args = build_parser().parse_args(argv)
  from mjx_quad import distributed
  distributed.maybe_initialize_distributed()  # multi-host launches only; before any jax call
  import jax
  from mjx_quad import checkpoint, compile_cache, faults, final_eval, run_dir, runner
  has_gpu = jax.default_backend() == "gpu"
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
                         export_all=args.export_all)
    if args.final_eval and not summary["stop_reason"].startswith("interrupted"):
      final_eval.run(os.path.join(out, run_dir.POLICY_SUBDIR), out, quiet=args.quiet)
  except (ValueError, checkpoint.CheckpointError, FileNotFoundError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  return 130 if summary["stop_reason"].startswith("interrupted") else 0


def _members(args, seed: int):
  from mjx_quad import population
  if args.sweep and args.population:
    raise ValueError("give --population (seeds of one configuration) or --sweep, not both")
  if args.sweep:
    return population.parse_sweep(args.sweep, seeds=args.seeds, base_seed=seed)
  if args.population and args.population > 1:
    return population.seeds_only(args.population, base_seed=seed)
  return None


if __name__ == "__main__":
  sys.exit(main())
