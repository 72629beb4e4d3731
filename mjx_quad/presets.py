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
      penalty, faults with onsets spread over the episode, and the seed reward with a 5x
      speed weight (K1 = 5: the gait eval's +-20 % speed band is what its failures miss, and
      -(v - v_target)^2 is weak inside it). On an H100 (6 learners in one jit) the online actor met
      the gait stop (>= 95 % twice) in 3 of 3 seeds by 140 s with K1 = 5, in 2 of 3 with K1 = 1
      (140 and 166 s); alone, `python train.py` (2048 robots) met it in 68.6 [65.6, 91.7] s over 6
      runs (3 seeds x 2) on an H200, compile included (README, "Results"). CPU-sized, it also averages
      the policy (actor_avg 0.001: the policy evaluated and exported is an EMA of the actor,
      whose gait swings from eval to eval on the CPU), and trains the `track` reward with the
      path error observed, no fault flags and a sway penalty (sway_weight -5): a gait in about
      5 min instead of 36 on 2 cores;
      benchmarks/gpu/train_and_eval.sh is the GPU sweep that is to set these numbers (speed
      weight x seeds, a bigger learner, the seed preset).
precise  `fast` with the `track` reward tuned for the seed's COM figures (<= 8 mm in x, <= 5 mm in
      y from the healthy robot's path, seed-sim): a path kernel 1 cm wide in x and 2 cm in y, the
      sway term K5 = -5, the path error observed and no fault flags, and trained past the gait
      (gait_consecutive 1000: the run goes on to max_time_s, exporting its best eval, of those
      that walk the one closest to the healthy path). On an H200 (job P of
      benchmarks/gpu/train_and_eval.sh: 3 seeds of it in one 6-learner population, 330 s) every
      seed walked by 104-127 s and the exported policies' seed-sim max |dx| / |dy| was
      3.8 [2.8, 5.7] / 3.4 [3.1, 5.7] mm; not yet timed alone on a card. CPU-sized (1500 s cap)
      the same settings gave 19.5 [7.7, 22.1] / 10.4 [6.5, 16.1] mm over 3 seeds (README, "Results").
"""
from __future__ import annotations

from typing import Dict

SEED = {
    "env": {"fall_penalty": 0.0, "reward": "seed"},
    "td3": {"actor_lr": 4e-4, "critic_lr": 2e-3, "tau": 0.001, "target_noise_clip": 0.5,
            "exploration": "ou"},
    "train": {"max_episodes": 20_000, "total_steps": 0},
}

FAST = {
    "env": {"fall_penalty": -10.0, "fault": "FR_knee:free@0..12", "reward_weights": (5.0, -20.0, -50.0, 25.0)},
    "td3": {"tau": 0.05, "gamma": 0.97, "exploration": "mixed", "sigma_min": 0.05, "sigma_max": 0.5,
            "critic_hidden": (512, 512), "actor_hidden": (256, 256)},
    "train": {"updates_per_iter": 32, "batch_size": 16384, "max_episodes": 0, "total_steps": 0,
              "max_time_s": 600.0},
}

# Without a GPU: CPU-sized robots and batches (the learning settings stay the preset's), and for
# `fast` the path-tracking reward with the path error observed, no fault flags and a sway penalty
# (sway_weight -5: K5*v_y^2): `python train.py` met the gait stop at 307 [300, 371] s over 3 CPU
# seeds (372 [370, 380] s without the sway term; the seed reward needed 2170 s for seed 0), with
# seed-sim's max |dx| / |dy| 49 [14, 64] / 32 [25, 35] mm (17 [13, 59] / 28 [21, 34] without it:
# within the spread). Paired in one population, the sway term met the gait first in 3 of 3 seeds
# (README, "Results").
CPU_ENV = {"fast": {"reward": "track", "observe_path": True, "observe_fault": False, "sway_weight": -5.0}}
CPU = {
    "seed": {"num_envs": 32, "batch_size": 256, "buffer_size": 200_000, "warmup_steps": 5_000},
    "fast": {"num_envs": 32, "batch_size": 512, "updates_per_iter": 8, "buffer_size": 200_000,
             "warmup_steps": 5_000, "max_time_s": 3600.0, "eval_every_s": 60.0, "eval_episodes": 8},
}
# Policy averaging on the CPU only: measured paired (averaged vs online actor, same evals), it reached
# the gait stop in 2 of 3 CPU seeds against 1 of 3; on an H100 (6 learners, K1 1 and 5 x 3 seeds)
# it lagged the online actor by 25-50 s of a 140 s time to gait (README, "Results").
CPU_TD3 = {"fast": {"critic_hidden": (256, 256), "actor_avg": 0.001}}

PRECISE = {
    "env": dict(FAST["env"], reward="track", observe_path=True, observe_fault=False, track_sigma=0.01,
                lateral_sigma=0.02, sway_weight=-5.0),
    "td3": dict(FAST["td3"]),
    "train": dict(FAST["train"], gait_consecutive=1000, max_time_s=330.0),
}
CPU["precise"] = dict(CPU["fast"], max_time_s=1500.0)
CPU_TD3["precise"] = dict(CPU_TD3["fast"])

PRESETS = {"seed": SEED, "fast": FAST, "precise": PRECISE}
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
