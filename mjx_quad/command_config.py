"""Velocity commands' configuration: `CommandConfig` (the joystick a robot is steered with: what is
drawn, per robot, at reset and again at random times) and its presets (`train.py --commands
none|default`). Beside `config.py`, whose EnvConfig holds one (`EnvConfig.commands`, None = walk
straight at target_speed, the paper's task); mjx_quad/sim/commands.py draws them.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional, Tuple

Range = Tuple[float, float]


@dataclasses.dataclass(frozen=True)
class CommandConfig:
  """A velocity command (vx, vy, yaw rate) per robot, in the torso's heading (yaw) frame: vx forward,
  vy to the left (m/s), yaw rate counter-clockwise seen from above (rad/s), as MuJoCo Playground's
  and legged_gym's joystick tasks command them.

  vx, vy, yaw_rate: (lo, hi) ranges, each drawn uniformly and independently.
  zero_share:       share of draws that are (0, 0, 0): stand still.
  resample_s:       (lo, hi) seconds until the next draw, uniform; the first draw is at reset.
  schedule:         ((t_start, vx, vy, yaw_rate), ...) from t_start 0 on, ascending: a fixed command
                    schedule (each segment holds until the next one starts) instead of the draws; an
                    eval's (mjx_quad/sim/commands.py parse_schedule). Empty: the draws.
  lin_sigma, yaw_sigma: the `command` reward's tracking widths, exp(-error^2 / sigma), (m/s)^2 and
                    (rad/s)^2. They belong to the ranges: Playground's Go1 width 0.25 suits its
                    commands of up to 1.5 m/s, but under these ranges it pays a robot that stands
                    still 76 % of what perfect tracking earns (Monte Carlo over the draws), and
                    run 11 (2026-12-25, H100) learned exactly that: 20 M steps standing. 0.02 / 0.06
                    pay standing 32 % and tracking at the joystick issue's RMS targets (0.05 m/s on
                    vx and vy, 0.1 rad/s) 80 %.
  """
  vx: Range = (-0.3, 0.5)
  vy: Range = (-0.2, 0.2)
  yaw_rate: Range = (-0.6, 0.6)
  zero_share: float = 0.1
  resample_s: Range = (2.0, 5.0)
  schedule: Tuple[Tuple[float, float, float, float], ...] = ()
  lin_sigma: float = 0.02
  yaw_sigma: float = 0.06

  def __post_init__(self):
    sched = tuple(tuple(float(x) for x in seg) for seg in self.schedule)
    object.__setattr__(self, "schedule", sched)
    if sched:
      if any(len(seg) != 4 or not all(math.isfinite(x) for x in seg) for seg in sched):
        raise ValueError(f"CommandConfig.schedule segments must be 4 finite numbers (t_start, vx, vy, "
                         f"yaw_rate), got {self.schedule!r}")
      starts = [seg[0] for seg in sched]
      if starts[0] != 0.0 or any(b <= a for a, b in zip(starts, starts[1:])):
        raise ValueError(f"CommandConfig.schedule must start at t 0 and ascend, got starts {starts}")
    for name in ("vx", "vy", "yaw_rate", "resample_s"):
      v = getattr(self, name)
      if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ValueError(f"CommandConfig.{name} must be a (lo, hi) pair, got {v!r}")
      v = tuple(float(x) for x in v)
      object.__setattr__(self, name, v)
      if not all(math.isfinite(x) for x in v):
        raise ValueError(f"CommandConfig.{name} must be finite, got {v!r}")
      if v[1] < v[0]:
        raise ValueError(f"CommandConfig.{name} range is inverted: lo {v[0]:g} > hi {v[1]:g}")
    if self.resample_s[0] <= 0:
      raise ValueError(f"CommandConfig.resample_s must be > 0 s, got {self.resample_s!r}")
    for name in ("lin_sigma", "yaw_sigma"):
      v = getattr(self, name)
      if not (isinstance(v, (int, float)) and 0.0 < float(v) < float("inf")):
        raise ValueError(f"CommandConfig.{name} must be a finite width > 0, got {v!r}")
      object.__setattr__(self, name, float(v))
    if not 0.0 <= self.zero_share <= 1.0:
      raise ValueError(f"CommandConfig.zero_share must be in [0, 1], got {self.zero_share!r}")

  @property
  def lows(self) -> Tuple[float, float, float]:
    return (self.vx[0], self.vy[0], self.yaw_rate[0])

  @property
  def highs(self) -> Tuple[float, float, float]:
    return (self.vx[1], self.vy[1], self.yaw_rate[1])


# Named presets (train.py --commands NAME): 'default' is the ranges.
COMMAND_PRESETS = {"none": None, "default": CommandConfig()}


def command_preset(name: str) -> Optional[CommandConfig]:
  if name not in COMMAND_PRESETS:
    raise ValueError(f"unknown command preset {name!r}; known: {', '.join(COMMAND_PRESETS)}")
  return COMMAND_PRESETS[name]
