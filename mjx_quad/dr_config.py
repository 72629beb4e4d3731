"""Domain randomization's configuration: `DRConfig` (what is randomized, per robot, at every reset),
the sensor-noise scales and the named presets (`train.py --dr none|default|hard`).

Beside `config.py`, whose EnvConfig holds a DRConfig (`EnvConfig.dr`); mjx_quad/sim/randomize.py
applies it in MJX and mjx_quad/evaluate/perturb.py in native MuJoCo.
"""
from __future__ import annotations

import dataclasses
from typing import Tuple

Range = Tuple[float, float]


@dataclasses.dataclass(frozen=True)
class DRConfig:
  """Domain randomization: per-robot physics, actuation and sensing, drawn at every reset.

  Every range is (lo, hi), drawn uniformly per robot (per joint where it says so) at each reset;
  lo == hi is a fixed value (a robustness variant), and the defaults are nominal physics (no
  randomization at all: the env then runs exactly as without DR). What each field does, in the
  terms another harness needs to reproduce it (mjx_quad/sim/randomize.py applies them in MJX,
  mjx_quad/evaluate/perturb.py in native MuJoCo):

  friction:           multiplier of every geom's sliding friction (floor and feet alike; a
                      contact takes the larger of its two geoms', so the contact's is scaled).
  mass_scale:         multiplier of every body's mass and rotational inertia.
  torso_mass_add:     kg added to the torso's mass (after mass_scale).
  com_offset:         the torso's centre of mass moved by a uniform draw in [-c, c] m per axis.
  damping_scale, armature_scale, frictionloss_scale: multipliers of the 12 joints' dof_damping,
                      dof_armature and dof_frictionloss (one draw per joint).
  motor_strength:     per joint: the motor's torque, and so its limit, times this (tau =
                      s * clip(PD, +-limit)); a free-swinging fault still gives exactly 0.
  kp_scale, kd_scale: per joint: the PD gains' error (the robot's kp, kd times this).
  latency_s:          action latency per robot, in s, rounded to the physics step: an action
                      computed at control step k acts from physics substep round(latency/dt)
                      on (the previous actions act before it).
  noise_level:        observation noise: uniform in [-1, 1] * level * the per-term scales of
                      OBS_NOISE_SCALE (rad, rad/s, unit vector, m/s), added to the measured
                      values before any observation scaling; the history holds the noisy values.
  push_speed:         m/s: a horizontal velocity kick of this magnitude (direction uniform)
                      added to the torso at random times, every push_interval_s.
  push_interval_s:    s between kicks, drawn anew after each kick; the first falls in
                      [0, interval].
  """
  friction: Range = (1.0, 1.0)
  mass_scale: Range = (1.0, 1.0)
  torso_mass_add: Range = (0.0, 0.0)
  com_offset: float = 0.0
  damping_scale: Range = (1.0, 1.0)
  armature_scale: Range = (1.0, 1.0)
  frictionloss_scale: Range = (1.0, 1.0)
  motor_strength: Range = (1.0, 1.0)
  kp_scale: Range = (1.0, 1.0)
  kd_scale: Range = (1.0, 1.0)
  latency_s: Range = (0.0, 0.0)
  noise_level: float = 0.0
  push_speed: Range = (0.0, 0.0)
  push_interval_s: Range = (5.0, 5.0)

  def __post_init__(self):
    for f in dataclasses.fields(self):
      v = getattr(self, f.name)
      if isinstance(v, (list, tuple)):
        v = tuple(float(x) for x in v)
        object.__setattr__(self, f.name, v)
        if len(v) != 2 or not all(x == x and abs(x) != float("inf") for x in v):
          raise ValueError(f"DRConfig.{f.name} must be a finite (lo, hi) pair, got {v!r}")
        if v[1] < v[0]:
          raise ValueError(f"DRConfig.{f.name} range is inverted: lo {v[0]:g} > hi {v[1]:g}")
        positive = f.name not in ("torso_mass_add",)
        if positive and v[0] < 0:
          raise ValueError(f"DRConfig.{f.name} must not be negative, got {v!r}")
      elif not (v == v and 0.0 <= v < float("inf")):
        raise ValueError(f"DRConfig.{f.name} must be finite and >= 0, got {v!r}")
    if self.push_interval_s[0] <= 0:
      raise ValueError(f"DRConfig.push_interval_s must be > 0, got {self.push_interval_s!r}")

  @property
  def enabled(self) -> bool:
    """Whether anything differs from nominal physics."""
    return self != DRConfig()


# Observation noise per measured quantity at noise_level 1 (MuJoCo Playground's Go1/Go2 scales):
# joint angles (rad), joint velocities (rad/s), gyro (rad/s), projected gravity (unit vector),
# body-frame linear velocity from an estimator (m/s).
OBS_NOISE_SCALE = {"joint_pos": 0.03, "joint_vel": 1.5, "gyro": 0.2, "gravity": 0.05, "lin_vel": 0.1}

# Named presets (train.py --dr NAME). 'default': what a sim-to-real run trains on; 'hard': wider.
DR_PRESETS = {
    "none": DRConfig(),
    "default": DRConfig(friction=(0.3, 1.25), mass_scale=(0.9, 1.35), torso_mass_add=(-0.5, 1.0),
                        com_offset=0.02, damping_scale=(0.8, 1.2), armature_scale=(0.8, 1.2),
                        frictionloss_scale=(0.5, 1.5), motor_strength=(0.55, 1.05),
                        kp_scale=(0.9, 1.1), kd_scale=(0.9, 1.1), latency_s=(0.0, 0.05),
                        noise_level=1.0, push_speed=(0.0, 1.0), push_interval_s=(2.0, 5.0)),
    "hard": DRConfig(friction=(0.2, 1.5), mass_scale=(0.8, 1.5), torso_mass_add=(-1.0, 2.0),
                     com_offset=0.04, damping_scale=(0.5, 1.5), armature_scale=(0.5, 1.5),
                     frictionloss_scale=(0.0, 2.0), motor_strength=(0.45, 1.1),
                     kp_scale=(0.8, 1.2), kd_scale=(0.8, 1.2), latency_s=(0.0, 0.06),
                     noise_level=1.5, push_speed=(0.0, 1.5), push_interval_s=(1.5, 4.0)),
}


def dr_preset(name: str) -> DRConfig:
  if name not in DR_PRESETS:
    raise ValueError(f"unknown domain randomization preset {name!r}; known: {', '.join(DR_PRESETS)}")
  return DR_PRESETS[name]
