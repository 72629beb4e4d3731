"""Frozen configuration dataclasses: one place for every tunable number.

Physics constants that belong to the robot (timestep, joint damping, PD gains
for the torque actuators) live in the MJCF (`models/quadruped.xml`) and are read
from the model at init; the numbers here are the *control* and *learning*
choices. Every dataclass is frozen (hashable), so it can be a static argument
of `jax.jit` and never changes under a compiled function.

This module holds the environment's (EnvConfig, FaultConfig) and re-exports the rest of the
vocabulary: domain randomization's from `dr_config.py`, the learner's (TD3Config, TrainConfig)
from `train_config.py`, velocity commands' (CommandConfig) from `command_config.py`.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional, Tuple

from mjx_quad.dr_config import (  # noqa: F401  (its names are part of the config vocabulary)
    DR_PRESETS, OBS_NOISE_SCALE, DRConfig, Range, dr_preset)
from mjx_quad.train_config import TD3Config, TrainConfig  # noqa: F401  (likewise)
from mjx_quad.command_config import COMMAND_PRESETS, CommandConfig, command_preset  # noqa: F401  (likewise)


@dataclasses.dataclass(frozen=True)
class FaultConfig:
  """Probabilities of the `random` fault sampler, drawn per robot at each reset.

  healthy_prob: share of robots with no fault at all.
  locked_prob:  share of faulty joints that lock (the rest swing free).
  onset_range_s: onset time drawn uniformly in [lo, hi] seconds.
  max_joints:   number of failed joints drawn uniformly in 1..max_joints, each on a
                different leg (so 1..4), each with its own onset and kind.
  joints:       joint names eligible for failure (empty = all 12).
  """
  healthy_prob: float = 0.1
  locked_prob: float = 0.5
  onset_range_s: Tuple[float, float] = (0.0, 0.0)
  max_joints: int = 1
  joints: Tuple[str, ...] = ()

  def __post_init__(self):
    for name in ("healthy_prob", "locked_prob"):
      v = getattr(self, name)
      if not 0.0 <= v <= 1.0:
        raise ValueError(f"FaultConfig.{name} must be in [0, 1], got {v!r}")
    lo, hi = self.onset_range_s
    if lo < 0 or hi < lo:
      raise ValueError(f"FaultConfig.onset_range_s must satisfy 0 <= lo <= hi, got {self.onset_range_s!r}")
    if not 1 <= self.max_joints <= 4:  # one failed joint per leg at most, 4 legs
      raise ValueError(f"FaultConfig.max_joints must be in 1..4 (one failed joint per leg), "
                       f"got {self.max_joints!r}")


OBS_KINDS = ("privileged", "onboard")


# the narrowest path kernel width (m) accepted: a floor far above where sigma^2 underflows in float32
# (sigma ~ 1e-19 m), where the kernel's r_dx / sigma^2 becomes 0/0 = NaN on the path
MIN_KERNEL_WIDTH_M = 1e-4


@dataclasses.dataclass(frozen=True)
class EnvConfig:
  """The environment: control, episode, reward and fault scenario.

  control_dt: control period Ts in seconds (25 ms, the seed's).
  episode_steps: steps per episode (400 = 10 s, the seed's).
  control_mode: 'pd' (action -> joint target within +-action_range_deg of the
    standing pose, PD to torque) or 'torque' (action * torque_limit).
  torque_limit: |tau| clip in N*m (25, the seed's).
  torque_limits: one |tau| clip per joint (12, in joint order), N*m; None = torque_limit on all.
    A robot spec's per-joint limits (its 'torque_limit' list, or its servos' force ranges) fill it.
  torque_speed: optional torque-speed limit (w_knee, w_max) in rad/s: a joint's limit holds up
    to |dq| = w_knee and falls linearly to 0 at |dq| = w_max (a motor's back-EMF); None = off.
  action_range_deg: joint target range around the standing pose (45, the seed's).
  kp, kd: PD gains (N*m/rad, N*m*s/rad).
  reward: 'seed' (the paper's), 'matlab', 'track', 'onboard' or 'command' (velocity-command tracking,
    with commands; see mjx_quad/sim/rewards.py).
  reward_weights: (K1, K2, K3, K4) of the seed reward (under 'onboard', K2 weights the yaw rate^2).
  track_sigma: width (m) of the `track` reward's path kernel exp(-((x - v_target*t)/sigma)^2).
  lateral_sigma: width (m) of that kernel in y, the lateral offset from the line:
    exp(-((x - v_target*t)/track_sigma)^2 - (y/lateral_sigma)^2); None (the default) = x only.
  sway_weight: K5 of the `track` reward's sway term K5*v_y^2 (v_y the torso's lateral speed,
    m/s; 0 = off, the default; negative penalises side-to-side sway).
  offset_weight: K6 of the `track` reward's offset term K6*|y| (y the lateral offset from the
    straight path, m; 0 = off, the default; unlike K2*y^2 its gradient stays K6 at small offsets).
  target_speed: desired forward speed v_target (m/s). 0.2 by default: under the
    seed reward a step earns K4*Ts/Tf = 0.0625 - (v_x - v_target)^2 - ..., so
    with v_target <= 0.25 m/s standing still is not worse than falling, and
    any gait near v_target beats both (see README, "reward").
  nominal_height: z_nom of r_Fs, the torso height (m) of the standing pose
    under the PD hold (measured: 0.262 m with kp=60, kd=1.5).
  fall_penalty: added to the reward on a fall (0 = the seed reward exactly).
  fault: spec in the grammar of `mjx_quad.sim.faults.parse` ('none', 'random',
    'FR_knee:free@0.2', ...); 'random' uses `fault_sampler`.
  observe_fault: append the active fault flags (free[12], locked[12]) to obs.
  observe_path: append the path error x - target_speed*t (m; the torso's forward position
    against the reference path that the `track` reward pays for, which the base observation
    lacks: without it that reward is not a function of what the policy sees).
  history: H, append the base observation (48 numbers; 42 onboard) of the previous H control
    steps (0 = none); with observe_fault off, the policy infers the fault itself.
  obs: 'privileged' (the seed's: torso height, lateral offset, world velocity, quaternion ...)
    or 'onboard' (only what a quadruped measures itself: projected gravity from the IMU's
    orientation, gyro, joint encoders, previous action; see mjx_quad/sim/observation.py).
  observe_body_vel: onboard only: append the torso's body-frame linear velocity, as a state
    estimator would give it (noise: OBS_NOISE_SCALE['lin_vel'] * dr.noise_level).
  observe_heading: onboard only: append the torso's heading (cos, sin of its yaw relative to the
    start: the IMU's orientation, zeroed by the deploy Controller at its first reading).
  heading_weight: K7 of the `onboard` reward's heading term K7*(1 - cos yaw) (0 = off, the default;
    negative holds the start's heading, which the actor sees only with observe_heading).
  observe_odometry: onboard only, with observe_body_vel: append the dead-reckoned path error
    (x_hat - target_speed*t, y_hat): the estimator's body-frame velocity rotated by the IMU's
    orientation and summed over the control steps since the start (its noise accumulates as a
    real odometer's drift does; the deploy Controller integrates it the same way).
  pay_on_path: the `onboard` reward pays its movement incentive K4*r_Km only on the reference path,
    times the `track` reward's kernel of widths track_sigma / lateral_sigma (the true position: a
    training signal; the actor sees the path only through observe_odometry). False: paid always.
  commands: velocity commands (CommandConfig: vx, vy, yaw rate drawn per robot at reset and at random
    times; observed as the term `command`), or None (the default): walk straight at target_speed.
  dr: domain randomization (DRConfig; the default: none).
  critic_obs: 'same' (the critic sees what the actor sees) or 'privileged' (an asymmetric critic:
    the observation ends with a critic-only term of privileged state, mjx_quad/sim/observation.py
    CRITIC_SOURCE, that the actor slices off; the exported policy never has it).
  min_height: torso height (m) under which the robot has fallen.
  max_tilt_deg: roll or pitch past which the robot has fallen.
  init_noise: uniform noise (rad) added to the home joint angles at reset.
  robot: path of a robot spec (JSON, see `mjx_quad/sim/robot_spec.py`; 'go2' names the
    vendored models/go2/go2.json) whose world `mjx_quad/sim/world.py` builds; None = our
    packaged robot, loaded as is. With a spec, kp, kd, torque_limit and
    nominal_height that keep the defaults above take the robot's values (its spec,
    else its position servos); values set explicitly win.
  """
  control_dt: float = 0.025
  episode_steps: int = 400
  control_mode: str = "pd"
  torque_limit: float = 25.0
  torque_limits: Optional[Tuple[float, ...]] = None
  torque_speed: Optional[Tuple[float, float]] = None
  action_range_deg: float = 45.0
  kp: float = 60.0
  kd: float = 1.5
  reward: str = "seed"
  reward_weights: Tuple[float, float, float, float] = (1.0, -20.0, -50.0, 25.0)
  target_speed: float = 0.2
  nominal_height: float = 0.26
  fall_penalty: float = 0.0
  fault: str = "FR_knee:free"
  fault_sampler: FaultConfig = FaultConfig()
  observe_fault: bool = True
  observe_path: bool = False
  history: int = 0
  obs: str = "privileged"
  observe_body_vel: bool = False
  observe_heading: bool = False
  heading_weight: float = 0.0
  observe_odometry: bool = False
  pay_on_path: bool = False
  commands: Optional[CommandConfig] = None
  dr: DRConfig = DRConfig()
  critic_obs: str = "same"
  min_height: float = 0.15
  max_tilt_deg: float = 60.0
  init_noise: float = 0.05
  model_path: Optional[str] = None  # None = the packaged models/quadruped.xml
  robot: Optional[str] = None  # robot spec path; None = our robot (see above)
  track_sigma: float = 0.05
  lateral_sigma: Optional[float] = None
  sway_weight: float = 0.0
  offset_weight: float = 0.0
  impl: str = "jax"  # MJX implementation: 'jax' | 'warp' (MuJoCo Warp, in MJX; needs warp-lang)
  warp_worlds: int = 16384  # impl 'warp': the most robots one vmapped batch may hold (contact buffers)

  def __post_init__(self):
    if self.impl not in ("jax", "warp"):
      raise ValueError(f"EnvConfig.impl must be 'jax' or 'warp', got {self.impl!r}")
    if not isinstance(self.warp_worlds, int) or self.warp_worlds < 1:
      raise ValueError(f"EnvConfig.warp_worlds must be a positive integer, got {self.warp_worlds!r}")
    if self.control_mode not in ("pd", "torque"):
      raise ValueError(f"EnvConfig.control_mode must be 'pd' or 'torque', got {self.control_mode!r}")
    if self.reward not in ("seed", "matlab", "track", "onboard", "command"):
      raise ValueError(f"EnvConfig.reward must be 'seed', 'matlab', 'track', 'onboard' or 'command', "
                       f"got {self.reward!r}")
    if self.commands is not None and not isinstance(self.commands, CommandConfig):
      raise ValueError(f"EnvConfig.commands must be a CommandConfig or None, got {self.commands!r}")
    if self.reward == "command" and self.commands is None:
      raise ValueError("EnvConfig.reward 'command' tracks velocity commands: it needs EnvConfig.commands")
    if self.commands is not None and self.reward != "command":
      raise ValueError(f"EnvConfig.commands are tracked by reward 'command' only (got {self.reward!r})")
    if not MIN_KERNEL_WIDTH_M <= self.track_sigma < float("inf"):
      raise ValueError(f"EnvConfig.track_sigma must be >= {MIN_KERNEL_WIDTH_M} m and finite, "
                       f"got {self.track_sigma!r}")
    if self.lateral_sigma is not None and not MIN_KERNEL_WIDTH_M <= self.lateral_sigma < float("inf"):
      raise ValueError(f"EnvConfig.lateral_sigma must be >= {MIN_KERNEL_WIDTH_M} m and finite, or None, "
                       f"got {self.lateral_sigma!r}")
    if self.episode_steps <= 0:
      raise ValueError(f"EnvConfig.episode_steps must be > 0, got {self.episode_steps!r}")
    if self.control_dt <= 0:
      raise ValueError(f"EnvConfig.control_dt must be > 0, got {self.control_dt!r}")
    if not isinstance(self.history, int) or self.history < 0:
      raise ValueError(f"EnvConfig.history must be a non-negative integer, got {self.history!r}")
    if self.torque_limit <= 0:
      raise ValueError(f"EnvConfig.torque_limit must be > 0, got {self.torque_limit!r}")
    if self.torque_limits is not None:
      lim = tuple(float(x) for x in self.torque_limits)
      if len(lim) != 12 or not all(0 < x < float("inf") for x in lim):
        raise ValueError(f"EnvConfig.torque_limits must be 12 positive numbers, got {self.torque_limits!r}")
      object.__setattr__(self, "torque_limits", lim)
    if self.torque_speed is not None:
      ws = tuple(float(x) for x in self.torque_speed)
      if len(ws) != 2 or not 0 <= ws[0] < ws[1] < float("inf"):
        raise ValueError(f"EnvConfig.torque_speed must be (w_knee, w_max) with 0 <= w_knee < w_max, "
                         f"got {self.torque_speed!r}")
      object.__setattr__(self, "torque_speed", ws)
    if len(self.reward_weights) != 4:
      raise ValueError(f"EnvConfig.reward_weights needs 4 numbers (K1..K4), got {self.reward_weights!r}")
    if self.obs not in OBS_KINDS:
      raise ValueError(f"EnvConfig.obs must be one of {', '.join(OBS_KINDS)}, got {self.obs!r}")
    if self.obs == "onboard" and self.observe_path:
      raise ValueError("EnvConfig.observe_path reads the world position: not with obs 'onboard'")
    if self.observe_body_vel and self.obs != "onboard":
      raise ValueError("EnvConfig.observe_body_vel is an onboard term (obs 'onboard')")
    if self.observe_heading and self.obs != "onboard":
      raise ValueError("EnvConfig.observe_heading is an onboard term (obs 'onboard')")
    if self.observe_odometry and not (self.obs == "onboard" and self.observe_body_vel):
      raise ValueError("EnvConfig.observe_odometry integrates the estimator's body velocity: it needs "
                       "obs 'onboard' and observe_body_vel")
    if self.pay_on_path and self.reward != "onboard":
      raise ValueError(f"EnvConfig.pay_on_path acts on the onboard reward's movement incentive: reward "
                       f"'onboard' (got {self.reward!r}; 'track' pays on the path already)")
    if not math.isfinite(self.heading_weight):
      raise ValueError(f"EnvConfig.heading_weight must be finite, got {self.heading_weight!r}")
    if self.heading_weight != 0.0 and self.reward != "onboard":
      raise ValueError(f"EnvConfig.heading_weight {self.heading_weight!r} acts on the onboard reward's "
                       f"heading term: reward 'onboard' (got {self.reward!r})")
    if self.critic_obs not in ("same", "privileged"):
      raise ValueError(f"EnvConfig.critic_obs must be 'same' or 'privileged', got {self.critic_obs!r}")
    if not isinstance(self.dr, DRConfig):
      raise ValueError(f"EnvConfig.dr must be a DRConfig, got {type(self.dr).__name__}")
    if self.robot is not None and self.model_path is not None:
      raise ValueError("EnvConfig.robot and EnvConfig.model_path are exclusive (a robot spec names its MJCF)")

  @property
  def episode_s(self) -> float:
    return self.control_dt * self.episode_steps
