"""train.py's flag table: every config field it sets, with its flag, argparse type and help.

`FLAGS` holds one (flag, config, field, type, help) row per field of EnvConfig ('env'),
FaultConfig ('fault', the 'random' sampler), TD3Config ('td3') and TrainConfig ('train'); train.py
adds each as an argument (default None: unset, so the preset and the dataclass default show
through) and fills the configs from those that were given. `BOOL_FIELDS` are the fields whose
0/1 flag becomes a bool; `RESUMABLE` the TrainConfig fields a --resume may change. The argparse
types (`_floats`, `_range`, `_nonneg_int`, `_pos_int`, `_widths`, `_xla_options`) answer a bad value with a one-line usage error.
A range is written `lo..hi` on every CLI (train.py, eval.py); the older `lo,hi` still parses, with a
one-line deprecation note on stderr.
"""
from __future__ import annotations

import argparse
import sys

from mjx_quad import config, xla_options
from mjx_quad.train import presets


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


def parse_range(s: str, allow_single: bool = False):
  """'lo..hi' -> (lo, hi) with lo <= hi; 'lo,hi' too, with a one-line deprecation note on stderr.
  allow_single: a lone number t -> t (eval.py's --onset S). ValueError (one line) otherwise."""
  text = s.strip()
  sep = ".." if ".." in text else ("," if "," in text else None)
  try:
    parts = [float(x) for x in text.split(sep)] if sep else [float(text)]
  except ValueError:
    parts = []
  if sep == "," and len(parts) == 2:
    print(f"note: the range {s!r} as lo,hi is deprecated; write {parts[0]:g}..{parts[1]:g}", file=sys.stderr)
  if len(parts) == 1 and allow_single and sep is None:
    return parts[0]
  if len(parts) != 2 or parts[0] > parts[1]:
    raise ValueError(f"expected a range lo..hi with lo <= hi{' or a number' if allow_single else ''}, got {s!r}")
  return parts[0], parts[1]


def _range(s):
  try:
    return parse_range(s)
  except ValueError as e:
    raise argparse.ArgumentTypeError(str(e))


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


def _xla_options(s):
  v = tuple(x.strip() for x in s.split(",") if x.strip())
  try:
    xla_options.parse(v)
  except ValueError as e:
    raise argparse.ArgumentTypeError(str(e))
  return v


def _dr(s):
  try:
    return config.dr_preset(s)
  except ValueError as e:
    raise argparse.ArgumentTypeError(str(e))


def _commands(s):
  try:
    return config.command_preset(s)
  except ValueError as e:
    raise argparse.ArgumentTypeError(str(e))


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
             "keep_checkpoints", "max_time_s", "eval_every_s", "eval_every_steps", "xla_options",
             "split_iteration", "max_restores")

# (flag, config, field, type, help). Defaults are shown from the dataclasses.
FLAGS = [
    # environment / scenario
    ("--fault", "env", "fault", str, "fault spec: none | random | FR_knee:free | FR_knee:free@0.2 | "
     "FR_knee:free@0..3 | RL_hip:locked@1.5,FR_knee:free (see mjx_quad/sim/faults.py)"),
    ("--reward", "env", "reward", str, "reward variant: seed (the paper's) | matlab | track (seed reward, "
     "movement incentive paid on the reference path x = v_target*t) | onboard (heading-frame speed, "
     "yaw rate: what an onboard actor can act on; mjx_quad/sim/rewards.py) | command (velocity-command "
     "tracking, with --commands)"),
    ("--reward-weights", "env", "reward_weights", _floats(4), "K1,K2,K3,K4 of the seed reward (--reward onboard: K2 weights the yaw rate^2)"),
    ("--track-sigma", "env", "track_sigma", float, "--reward track: width of the path kernel, m"),
    ("--lateral-sigma", "env", "lateral_sigma", float, "--reward track: width of the path kernel in y, m "
     "(unset = the kernel sees x only)"),
    ("--sway-weight", "env", "sway_weight", float, "--reward track: K5 of its sway term K5*v_y^2; --reward onboard: of its sideways-speed term (0 = off)"),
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
    ("--robot", "env", "robot", str, "robot spec JSON (mjx_quad/sim/robot_spec.py; 'go2' = the vendored Unitree Go2, "
     "models/go2/go2.json); its gains and nominal height fill --kp/--kd/--torque-limit/--nominal-height "
     "left at their defaults (default: our robot, models/quadruped.xml)"),
    ("--observe-fault", "env", "observe_fault", int, "1: fault flags in the observation, 0: hidden"),
    ("--observe-path", "env", "observe_path", int, "1: the path error x - v_target*t in the observation "
     "(what --reward track pays for)"),
    ("--history", "env", "history", _nonneg_int, "H: append the base observation of the previous H "
     "control steps (fault inference from the robot's own sensing with --observe-fault 0)"),
    ("--torque-limits", "env", "torque_limits", _floats(12), "one torque limit per joint, N*m, 12 "
     "comma-separated in joint order (default: --torque-limit on all, or the robot spec's per-joint limits)"),
    ("--torque-speed", "env", "torque_speed", _floats(2), "torque-speed limit w_knee,w_max in rad/s: full "
     "torque up to |dq| = w_knee, falling linearly to 0 at w_max (default: off)"),
    ("--obs", "env", "obs", str, "what the policy observes: privileged (the seed's: torso height, lateral "
     "offset, world velocity) | onboard (a robot's own sensors: IMU gravity, gyro, joint encoders, "
     "previous action; mjx_quad/sim/observation.py)"),
    ("--observe-body-vel", "env", "observe_body_vel", int, "--obs onboard, 1: also the body-frame linear "
     "velocity of a state estimator (with its noise under --dr)"),
    ("--observe-heading", "env", "observe_heading", int, "--obs onboard, 1: also the heading (cos, sin of "
     "the IMU's yaw relative to the start)"),
    ("--heading-weight", "env", "heading_weight", float, "--reward onboard: K7 of its heading term K7*(1 - cos yaw) "
     "(0 = off)"),
    ("--observe-odometry", "env", "observe_odometry", int, "--obs onboard with --observe-body-vel 1, 1: also the "
     "dead-reckoned path error (the estimator's velocity integrated since the start, its noise drifting)"),
    ("--pay-on-path", "env", "pay_on_path", int, "--reward onboard, 1: pay its movement incentive on the reference "
     "path only (the track reward's kernel, --track-sigma / --lateral-sigma)"),
    ("--commands", "env", "commands", _commands, "velocity commands: none (walk straight at --target-speed) | "
     "default (vx -0.3..0.5, vy -0.2..0.2 m/s, yaw rate -0.6..0.6 rad/s, 10 %% zero, redrawn every 2-5 s; "
     "mjx_quad/command_config.py); needs --reward command"),
    ("--dr", "env", "dr", _dr, "domain randomization preset: none | default | hard (friction, masses, COM, "
     "joint damping/armature/friction, motor strength, kp/kd error, latency 0-50 ms, sensor noise, pushes; "
     "mjx_quad/dr_config.py DR_PRESETS)"),
    ("--random-healthy-prob", "fault", "healthy_prob", float, "'random' faults: share of healthy robots"),
    ("--random-locked-prob", "fault", "locked_prob", float, "'random' faults: share of locked (vs free) joints"),
    ("--random-onset", "fault", "onset_range_s", _range, "'random' faults: onset range lo..hi in s "
     "(lo,hi: deprecated)"),
    ("--random-max-joints", "fault", "max_joints", _pos_int, "'random' faults: at most this many joints fail "
     "(>= 2: the gait eval adds 24 fixed double faults, 2 per pair class; mjx_quad/evaluate/pairs.py)"),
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
    ("--gait-consecutive", "train", "gait_consecutive", _pos_int, "gait stop: N evals in a row at that "
     "rate; after a pass the confirming evals run at the next iterations, on fresh starts, for N <= 5 (a larger "
     "N keeps --eval-every between them; a large one trains on to the time cap, exporting the best eval: "
     "success, then the COM path)"),
    ("--max-time", "train", "max_time_s", float, "stop (and save) after this many seconds of wall-clock"),
    ("--fault-balance", "train", "fault_balance", float, "'random' faults: balanced sampling B in [0, 1]: "
     "a share B of the faulty robots drawn in proportion to each condition's failure rate in the "
     "latest gait eval (mjx_quad/train/fault_mix.py; 0 = off)"),
    ("--eval-compile-ahead", "train", "eval_compile_ahead", str, "auto | on | off: compile the gait eval in a "
     "thread beside the first iteration (runs bounded by time alone; auto: on except on a CPU backend, "
     "where it delayed the first eval by 22-30 s on 2 cores)"),
    ("--split-iteration", "train", "split_iteration", int, "1: the iteration as two jits (the env steps, the "
     "updates) that compile side by side in two threads, then run one after the other (one device)"),
    ("--xla-options", "train", "xla_options", _xla_options, "comma-separated XLA compile options of the "
     "trainer's own jits, name=value (e.g. xla_gpu_enable_triton_gemm=false,xla_gpu_autotune_level=0; "
     "mjx_quad/xla_options.py): unlike XLA_FLAGS, nothing else the process compiles gets them"),
    ("--max-restores", "train", "max_restores", _pos_int, "divergence guard: an iteration whose updates give a "
     "non-finite loss or parameter is dropped (the learner goes back to its last finite state); after this "
     "many in a row the learner has diverged, and the run stops once every learner has (exit status 1)"),
    ("--curriculum", "train", "curriculum", int, "'random' faults, 1: the fault share (from a half) and the "
     "onset range (from the episode start) grow with the gait eval's success"),
]
BOOL_FIELDS = ("observe_fault", "observe_path", "observe_body_vel", "observe_heading", "observe_odometry",
               "pay_on_path", "normalize_obs", "save_buffer", "critic_layer_norm", "curriculum",
               "split_iteration")
