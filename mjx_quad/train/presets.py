"""Named training recipes: `--preset seed` (the paper's Table 1), `--preset fast` (the default) and
`--preset precise` (the seed's COM figures).

A preset is a set of config overrides on top of the dataclass defaults; explicit
command-line flags override the preset. Each preset has a GPU form and, for a
machine without a GPU, a CPU-sized form (fewer robots, smaller batches).

seed  Table 1 of the paper exactly: actor lr 4e-4, critic lr 2e-3, tau 0.001,
      target-noise clip 0.5, 400 steps per 10 s episode, 25 N*m, +-45 deg, OU
      exploration, 20,000 episodes (counted as a step budget of 20,000 x 400 env
      steps), the seed reward with no fall penalty. What the paper leaves open
      (gamma 0.99, widths 256x256, batch, updates per step) is ours.
fast  a FastTD3-style recipe: fast target updates (tau 0.05), gamma 0.97, per-robot
      exploration scales, a wider critic, 32 samples per collected transition, a fall
      penalty, faults with onsets spread over the episode, and the `track` reward (the seed
      reward's terms with the movement incentive paid on the reference path x = v_target*t,
      a 5x speed weight K1 = 5, the sway term K5 = -5) with the path error observed and no
      fault flags. On a GPU its path kernel is 1 cm wide in x and 2 cm in y: alone on an H200
      (`python train.py`, 2048 robots, 3 seeds, 2026-12-22) it met the gait stop (>= 95 % twice)
      in 69.7 [69.0, 71.5] s after launch, compile included, with seed-sim max |dx| / |dy|
      5.8 [5.2, 9.0] / 5.3 [4.8, 7.6] mm from the healthy path; the seed reward it replaced
      (K1 = 5, fault flags observed) met it in 68.6 [65.6, 91.7] s over 6 runs at 45 [32, 109] /
      19 [15, 26] mm (README, "Results"). CPU-sized, the kernel is 5 cm in x alone and the policy
      evaluated and exported is an EMA of the actor (actor_avg 0.001: the online actor's gait
      swings from eval to eval on the CPU), with 16 updates of 256 per iteration: a gait in
      0.48 M env steps at the median of 6 seeds (5-15 min on 2 cores, 2026-12-23; the seed reward
      took 36 min); benchmarks/gpu/train_and_eval.sh holds the GPU sweeps behind these numbers.
onboard  `fast` for a real robot: the onboard observation (IMU gravity, gyro, joint encoders,
      previous action, fault flags, a 3-step history; no world position, velocity or height) with a
      state estimator's body-frame velocity and the heading (the IMU's yaw relative to the start,
      paid K7 = -0.1 on 1 - cos yaw), under the default domain randomization (latency 0-50 ms,
      motor strength 0.55-1.05, friction 0.3-1.25, masses, sensor noise, pushes:
      mjx_quad/dr_config.py DR_PRESETS). The path error is not observable onboard, so the reward is
      `onboard` (heading-frame speed K1 = 5, gyro yaw rate^2 K2 = -0.2, sideways speed^2 K5 = -1, the
      seed's height and movement terms) with the fall penalty, and the critic is asymmetric
      (critic_obs 'privileged': it also sees height, world velocity, lateral offset, fault flags and
      the DR draw; the actor and the exported policy do not). Measured on one H100 (2026-12-25,
      FR-knee specialist, docs/real_robot.md): with the heading, 3 learners alone on the card for
      420 s (22.9 M env steps each) all walked the fault in 32 of 32 seed-sim starts, and in native
      MuJoCo the median seed stayed up in 100 % of the cells under every perturbation but the pushes
      (83 % at 1.0 m/s); without it, 6 learners sharing the card for 270 s (4.0 M each) gave 1 of 3
      seeds that walks the fault (the two runs differ in steps as well: not separated). Without the
      estimator's velocity, or with the seed reward's unobservable y^2, no seed walked the fault; with
      K2 = -0.5 and K5 = -5 a flailing robot's step cost more than a fall and every learner fell in 0.3 s.
joystick `onboard` with velocity commands (vx -0.3..0.5, vy -0.2..0.2 m/s, yaw rate -0.6..0.6 rad/s,
      10 % zero, redrawn every 2-5 s) observed and tracked by the `command` reward, every single fault
      (--fault random, onsets in 0-5 s); its gait eval walks the one command (target_speed, 0, 0). Not yet trained on a GPU.
precise  `fast` trained past the gait for the seed's COM figures (<= 8 mm in x, <= 5 mm in y from
      the healthy robot's path, seed-sim): gait_consecutive 1000, so the run goes on to max_time_s
      (330 s), exporting its best eval: of those that walk, the one closest to the healthy path.
      On an H200 (job P of benchmarks/gpu/train_and_eval.sh: 3 seeds of it in one 6-learner
      population, 330 s) every seed walked by 104-127 s and the exported policies' seed-sim max
      |dx| / |dy| was 3.8 [2.8, 5.7] / 3.4 [3.1, 5.7] mm. CPU-sized (1500 s cap, and there the
      1-cm / 2-cm kernel too) the same settings gave 19.5 [7.7, 22.1] / 10.4 [6.5, 16.1] mm over 3
      seeds (README, "Results").
"""
from __future__ import annotations

from typing import Dict

from mjx_quad.config import COMMAND_PRESETS, DR_PRESETS, FaultConfig

SEED = {
    "env": {"fall_penalty": 0.0, "reward": "seed"},
    "td3": {"actor_lr": 4e-4, "critic_lr": 2e-3, "tau": 0.001, "target_noise_clip": 0.5,
            "exploration": "ou"},
    "train": {"max_episodes": 20_000, "total_steps": 0},
}

# The `track` reward as the default trains it: the path error observed, no fault flags, the sway term.
TRACK = {"reward": "track", "observe_path": True, "observe_fault": False, "sway_weight": -5.0}
# On a GPU with the 1-cm / 2-cm path kernel: alone on an H200, 3 seeds, the gait stop at 69.7 [69.0,
# 71.5] s (the seed reward: 68.6 [65.6, 91.7] s over 6 runs), seed-sim max |dx| / |dy| 5.8 [5.2, 9.0]
# / 5.3 [4.8, 7.6] mm (the seed reward: 45 [32, 109] / 19 [15, 26] mm; README, "Results").
FAST = {
    "env": {"fall_penalty": -10.0, "fault": "FR_knee:free@0..12", "reward_weights": (5.0, -20.0, -50.0, 25.0),
            **TRACK, "track_sigma": 0.01, "lateral_sigma": 0.02},
    "td3": {"tau": 0.05, "gamma": 0.97, "exploration": "mixed", "sigma_min": 0.05, "sigma_max": 0.5,
            "critic_hidden": (512, 512), "actor_hidden": (256, 256)},
    "train": {"updates_per_iter": 32, "batch_size": 16384, "max_episodes": 0, "total_steps": 0,
              "max_time_s": 600.0},
}

# Without a GPU: CPU-sized robots and batches (the learning settings stay the preset's), and for
# `fast` the path-tracking reward with the path error observed, no fault flags and a sway penalty
# (sway_weight -5: K5*v_y^2): `python train.py` (8 updates of 512 then) met the gait stop at
# 307 [300, 371] s over 3 CPU seeds (372 [370, 380] s without the sway term; the seed reward
# needed 2170 s for seed 0), with seed-sim's max |dx| / |dy| 49 [14, 64] / 32 [25, 35] mm
# (17 [13, 59] / 28 [21, 34] without it: within the spread). Paired in one population, the sway
# term met the gait first in 3 of 3 seeds (README, "Results").
# CPU-sized, the kernel stays the dataclass default's 5 cm in x alone (the narrow one is unmeasured
# in a CPU run that stops at the gait; `precise` keeps it).
CPU_ENV = {"fast": {**TRACK, "track_sigma": 0.05, "lateral_sigma": None}}
CPU = {
    "seed": {"num_envs": 32, "batch_size": 256, "buffer_size": 200_000, "warmup_steps": 5_000},
    # 16 updates of 256 per iteration (since 2026-12-23; 8 of 512 before, the same samples per
    # transition): the gait stop in 6 of 6 CPU seeds against 4 of 6, in 0.48 M env steps at the
    # median against 0.60 M, first in 5 of 6 (README, "More updates of a smaller batch, on the CPU")
    "fast": {"num_envs": 32, "batch_size": 256, "updates_per_iter": 16, "buffer_size": 200_000,
             "warmup_steps": 5_000, "max_time_s": 3600.0, "eval_every_s": 60.0, "eval_episodes": 8},
}
# Policy averaging on the CPU only: measured paired (averaged vs online actor, same evals), it reached
# the gait stop in 2 of 3 CPU seeds against 1 of 3; on an H100 (6 learners, K1 1 and 5 x 3 seeds)
# it lagged the online actor by 25-50 s of a 140 s time to gait (README, "Results").
CPU_TD3 = {"fast": {"critic_hidden": (256, 256), "actor_avg": 0.001}}

PRECISE = {
    "env": dict(FAST["env"]),
    "td3": dict(FAST["td3"]),
    "train": dict(FAST["train"], gait_consecutive=1000, max_time_s=330.0),
}
# `precise` keeps the 8 updates of 512 its CPU COM figures were measured with
CPU["precise"] = dict(CPU["fast"], batch_size=512, updates_per_iter=8, max_time_s=1500.0)
CPU_TD3["precise"] = dict(CPU_TD3["fast"])

ONBOARD = {
    "env": dict({k: v for k, v in FAST["env"].items() if k not in TRACK or k == "observe_fault"},
                reward="onboard", reward_weights=(5.0, -0.2, -50.0, 25.0), sway_weight=-1.0,
                observe_fault=True, obs="onboard", observe_body_vel=True, observe_heading=True,
                heading_weight=-0.1, history=3, dr=DR_PRESETS["default"], critic_obs="privileged"),
    "td3": dict(FAST["td3"]),
    "train": dict(FAST["train"]),
}
ONBOARD["env"].pop("track_sigma"), ONBOARD["env"].pop("lateral_sigma")
CPU["onboard"] = dict(CPU["fast"])
CPU_TD3["onboard"] = dict(CPU_TD3["fast"])

# `onboard` steered by a joystick: velocity commands drawn per robot (mjx_quad/command_config.py's
# default ranges) and the `command` reward; no heading term (a turning robot is not to hold its start's
# heading), every fault of the random sampler. Run 11 (one H100, 2026-12-25) stood still under tracking
# widths of 0.25 (docs/joystick.md); the widths are now the commands' (CommandConfig.lin_sigma / yaw_sigma).
JOYSTICK = {
    "env": dict({k: v for k, v in ONBOARD["env"].items() if k not in ("heading_weight", "sway_weight")},
                reward="command", commands=COMMAND_PRESETS["default"], reward_weights=(1.0, 0.5, -50.0, 25.0),
                observe_heading=False, fault="random", fault_sampler=FaultConfig(onset_range_s=(0.0, 5.0))),
    "td3": dict(FAST["td3"]),
    "train": dict(FAST["train"]),
}
CPU["joystick"] = dict(CPU["fast"])
CPU_TD3["joystick"] = dict(CPU_TD3["fast"])

PRESETS = {"seed": SEED, "fast": FAST, "precise": PRECISE, "onboard": ONBOARD, "joystick": JOYSTICK}
DEFAULT = "fast"


def overrides(name: str, has_gpu: bool) -> Dict[str, Dict]:
  """{'env': {...}, 'td3': {...}, 'train': {...}} for preset `name` on this machine."""
  if name not in PRESETS:
    raise ValueError(f"unknown preset {name!r} (choose from {', '.join(PRESETS)})")
  out = {g: dict(v) for g, v in PRESETS[name].items()}
  if not has_gpu:
    out["env"].update(CPU_ENV.get(name, {}))
    out["train"].update(CPU[name])
    out["td3"].update(CPU_TD3.get(name, {}))
  return out
