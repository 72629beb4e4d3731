"""Reward functions: each term a small named function of the robot's state.

`seed`  (the paper, exactly):  r = K1*r_v + K2*r_yo + K3*r_Fs + K4*r_Km
          r_v  = -(v_x - v_target)^2     forward-velocity error
          r_yo = y^2                     lateral offset from the straight path y = 0
          r_Fs = (z - z_nom)^2           torso height error ("vibration")
          r_Km = Ts / Tf                 movement incentive, per step
        K = (1, -20, -50, 25) by default.
`matlab` (MathWorks' quadruped DDPG example, the seed's ancestor):
          r = v_x + 25*Ts/Tf - 50*(z - z_nom)^2 - 20*pitch^2 - 0.02*sum(u_prev^2)
        with u_prev the previous action in [-1, 1].
`track`  (ours, beyond the paper): the seed reward with its movement incentive
         paid only on the reference path, so the faulty robot follows where the
         healthy one would be instead of only matching its speed on average:
          r = K1*r_v + K2*r_yo + K3*r_Fs + K4*r_Km*r_track
          r_track = exp(-((x - v_target*t) / track_sigma)^2), x the torso's forward
          position (0 at reset), t the episode time. With EnvConfig.lateral_sigma set, the
          kernel holds y to the line as well: r_track = exp(-((x - v_target*t)/track_sigma)^2
          - (y/lateral_sigma)^2) (None, the default: x only). The terms carry the squared path
          error r_dx = (x - v_target*t)^2, so a learner of a population may pay its own widths.
        r_v keeps a gradient towards the speed when the robot is far off the path.
        Optional sway term (off by default): + K5*r_vy, r_vy = v_y^2 the torso's lateral
        (world y) speed squared, K5 = EnvConfig.sway_weight (<= 0 penalises side-to-side sway).
        Optional offset term (off by default): + K6*r_ya, r_ya = |y|, K6 = EnvConfig.offset_weight:
        a constant pull towards the line where K2*y^2 fades (at 10 mm K2*y^2 costs 0.002 a step).
`onboard` (ours, for the onboard observation): the seed reward with every term a function of what
         the robot can sense over a few steps, so that the actor can act on it. The seed's
         r_yo = y^2 (the world lateral offset) grows without bound once the heading drifts, and an
         actor without world position cannot see it (measured: 0 % gait, GPU, docs/real_robot.md):
          r = K1*r_vh + K2*r_wz + K3*r_Fs + K4*r_Km + K5*r_vs
          r_vh = -(v_fwd - v_target)^2   forward speed along the torso's heading (yaw frame)
          r_wz = w_z^2                   the gyro's yaw rate, rad/s (K2 < 0 holds the heading)
          r_vs = v_side^2                sideways speed in the yaw frame (K5 = EnvConfig.sway_weight)
         and + K7*r_hd, r_hd = 1 - cos(yaw), the heading's error from the start's (about yaw^2 / 2 near
         it, at most 2, so a robot turned away never pays more than 2*|K7| a step; K7 =
         EnvConfig.heading_weight, 0 by default: observable only with EnvConfig.observe_heading).
         With EnvConfig.pay_on_path the movement incentive is paid on the reference path only, as
         `track` pays it: K4*r_Km*r_track (its kernel of track_sigma / lateral_sigma; the actor
         sees its path through EnvConfig.observe_odometry).

`command` (ours, for velocity commands, EnvConfig.commands; in the style of MuJoCo Playground's and
         legged_gym's joystick tasks): with the command c = (c_x, c_y, c_w) in the heading frame,
          r = exp(-((v_fwd - c_x)^2 + (v_side - c_y)^2) / s_v) + 0.5 * exp(-(w_z - c_w)^2 / s_w)
              - 2 v_z^2 - 0.05 (w_x^2 + w_y^2) - 5 (roll^2 + pitch^2) + K3*r_Fs + K4*r_Km
         (s_v, s_w = CommandConfig.lin_sigma, yaw_sigma, 0.02 and 0.06 by default: widths that
         scale with the command ranges; COMMAND_WEIGHTS); a step is worth at most 1.5625, so
         living pays.

Inputs are a `RewardInputs` of scalars for ONE robot (cmd: 3 numbers); the env vmaps.
"""
from __future__ import annotations

from typing import Dict, NamedTuple, Optional, Tuple

import jax
import jax.numpy as jnp

from mjx_quad.config import EnvConfig


class RewardInputs(NamedTuple):
  v_x: jax.Array         # forward (world x) velocity of the torso, m/s
  y: jax.Array           # lateral offset from the straight path, m
  z: jax.Array           # torso height, m
  pitch: jax.Array       # rad
  prev_action: jax.Array # [12] action of the previous step, in [-1, 1]
  x: jax.Array = 0.0     # forward (world x) position of the torso, m (0 at reset)
  t: jax.Array = 0.0     # time since the episode started, s
  v_y: jax.Array = 0.0   # lateral (world y) velocity of the torso, m/s
  v_fwd: jax.Array = 0.0   # torso velocity along its heading (the yaw frame's x), m/s
  v_side: jax.Array = 0.0  # torso velocity across its heading (the yaw frame's y), m/s
  w_z: jax.Array = 0.0     # torso yaw rate in the body frame (the gyro's z), rad/s
  yaw: jax.Array = 0.0     # torso heading relative to the start (ZYX yaw), rad
  cmd: jax.Array = (0.0, 0.0, 0.0)  # velocity command (vx, vy m/s, yaw rate rad/s), heading frame
  v_z: jax.Array = 0.0     # vertical (world z) velocity of the torso, m/s
  roll: jax.Array = 0.0    # rad
  w_xy: jax.Array = 0.0    # roll and pitch rates squared, summed (the gyro's x^2 + y^2), rad^2/s^2


def quat_to_rpy(q: jax.Array) -> jax.Array:
  """(w, x, y, z) -> (roll, pitch, yaw), ZYX convention, radians."""
  w, x, y, z = q[0], q[1], q[2], q[3]
  roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
  pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
  yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
  return jnp.stack([roll, pitch, yaw])


def inputs(qpos: jax.Array, qvel: jax.Array, t: jax.Array, prev_action: jax.Array,
           cmd: Optional[jax.Array] = None) -> RewardInputs:
  """One robot's RewardInputs from MuJoCo's qpos / qvel (free joint first) at time t."""
  rpy = quat_to_rpy(qpos[3:7])
  c, s = jnp.cos(rpy[2]), jnp.sin(rpy[2])
  vx, vy = qvel[0], qvel[1]
  return RewardInputs(
      v_x=vx, y=qpos[1], z=qpos[2], pitch=rpy[1], prev_action=prev_action, x=qpos[0],
      t=t, v_y=vy, v_fwd=c * vx + s * vy, v_side=c * vy - s * vx, w_z=qvel[5], yaw=rpy[2],
      cmd=jnp.zeros(3) if cmd is None else cmd, v_z=qvel[2], roll=rpy[0],
      w_xy=jnp.square(qvel[3]) + jnp.square(qvel[4]))


def r_v(x: RewardInputs, cfg: EnvConfig) -> jax.Array:
  return -jnp.square(x.v_x - cfg.target_speed)


def r_yo(x: RewardInputs, cfg: EnvConfig) -> jax.Array:
  return jnp.square(x.y)


def r_Fs(x: RewardInputs, cfg: EnvConfig) -> jax.Array:
  return jnp.square(x.z - cfg.nominal_height)


def r_Km(x: RewardInputs, cfg: EnvConfig) -> jax.Array:
  return jnp.asarray(cfg.control_dt / cfg.episode_s, jnp.float32)


SEED_TERMS = {"r_v": r_v, "r_yo": r_yo, "r_Fs": r_Fs, "r_Km": r_Km}


def seed(x: RewardInputs, cfg: EnvConfig) -> Tuple[jax.Array, Dict[str, jax.Array]]:
  terms = {name: fn(x, cfg) for name, fn in SEED_TERMS.items()}
  reward = sum(k * terms[name] for k, name in zip(cfg.reward_weights, SEED_TERMS))
  return reward, terms


def matlab(x: RewardInputs, cfg: EnvConfig) -> Tuple[jax.Array, Dict[str, jax.Array]]:
  terms = {
      "m_vx": x.v_x,
      "m_alive": 25.0 * r_Km(x, cfg),
      "m_height": -50.0 * r_Fs(x, cfg),
      "m_pitch": -20.0 * jnp.square(x.pitch),
      "m_effort": -0.02 * jnp.sum(jnp.square(x.prev_action)),
  }
  return sum(terms.values()), terms


def r_dx(x: RewardInputs, cfg: EnvConfig) -> jax.Array:
  return jnp.square(x.x - cfg.target_speed * x.t)


def path_kernel(r_dx2, r_yo2, track_sigma, lateral_sigma) -> jax.Array:
  """exp(-r_dx/track_sigma^2 - r_yo/lateral_sigma^2) from the squared errors r_dx = (x - v_target*t)^2
  and r_yo = y^2; lateral_sigma None, or 0 (a learner's "off", `mjx_quad.agent.hparams`): x only. The widths
  may be traced (a population's per-learner values)."""
  exponent = r_dx2 / jnp.square(track_sigma)
  if lateral_sigma is not None:
    on = jnp.asarray(lateral_sigma) > 0
    exponent = exponent + jnp.where(on, r_yo2 / jnp.square(jnp.where(on, lateral_sigma, 1.0)), 0.0)
  return jnp.exp(-exponent)


def r_track(x: RewardInputs, cfg: EnvConfig) -> jax.Array:
  return path_kernel(r_dx(x, cfg), r_yo(x, cfg), cfg.track_sigma, cfg.lateral_sigma)


def r_vy(x: RewardInputs, cfg: EnvConfig) -> jax.Array:
  return jnp.square(x.v_y)


def r_ya(x: RewardInputs, cfg: EnvConfig) -> jax.Array:
  return jnp.abs(x.y)


def track(x: RewardInputs, cfg: EnvConfig) -> Tuple[jax.Array, Dict[str, jax.Array]]:
  terms = {name: fn(x, cfg) for name, fn in SEED_TERMS.items()}
  terms["r_dx"] = r_dx(x, cfg)
  terms["r_track"] = path_kernel(terms["r_dx"], terms["r_yo"], cfg.track_sigma, cfg.lateral_sigma)
  terms["r_vy"] = r_vy(x, cfg)
  terms["r_ya"] = r_ya(x, cfg)
  k1, k2, k3, k4 = cfg.reward_weights
  reward = (k1 * terms["r_v"] + k2 * terms["r_yo"] + k3 * terms["r_Fs"]
            + k4 * terms["r_Km"] * terms["r_track"] + cfg.sway_weight * terms["r_vy"]
            + cfg.offset_weight * terms["r_ya"])
  return reward, terms


def onboard(x: RewardInputs, cfg: EnvConfig) -> Tuple[jax.Array, Dict[str, jax.Array]]:
  terms = {"r_vh": -jnp.square(x.v_fwd - cfg.target_speed), "r_wz": jnp.square(x.w_z),
           "r_Fs": r_Fs(x, cfg), "r_Km": r_Km(x, cfg), "r_vs": jnp.square(x.v_side),
           "r_hd": 1.0 - jnp.cos(x.yaw)}
  km = terms["r_Km"]
  if cfg.pay_on_path:  # the movement incentive only on the reference path, as `track` pays it
    terms["r_dx"], terms["r_yo"] = r_dx(x, cfg), r_yo(x, cfg)
    terms["r_track"] = path_kernel(terms["r_dx"], terms["r_yo"], cfg.track_sigma, cfg.lateral_sigma)
    km = km * terms["r_track"]
  k1, k2, k3, k4 = cfg.reward_weights
  reward = (k1 * terms["r_vh"] + k2 * terms["r_wz"] + k3 * terms["r_Fs"] + k4 * km
            + cfg.sway_weight * terms["r_vs"] + cfg.heading_weight * terms["r_hd"])
  return reward, terms


# The command reward's weights; its tracking widths are the commands' (CommandConfig.lin_sigma,
# yaw_sigma: they scale with the ranges), its height and alive terms take K3, K4 of reward_weights.
COMMAND_WEIGHTS = {"r_cv": 1.0, "r_cw": 0.5, "r_vz": -2.0, "r_wxy": -0.05, "r_tilt": -5.0}


def command(x: RewardInputs, cfg: EnvConfig) -> Tuple[jax.Array, Dict[str, jax.Array]]:
  cmd, cc = jnp.asarray(x.cmd), cfg.commands
  terms = {"r_cv": jnp.exp(-(jnp.square(x.v_fwd - cmd[0]) + jnp.square(x.v_side - cmd[1])) / cc.lin_sigma),
           "r_cw": jnp.exp(-jnp.square(x.w_z - cmd[2]) / cc.yaw_sigma),
           "r_vz": jnp.square(x.v_z), "r_wxy": jnp.asarray(x.w_xy), "r_tilt": jnp.square(x.roll) + jnp.square(x.pitch),
           "r_Fs": r_Fs(x, cfg), "r_Km": r_Km(x, cfg)}
  _, _, k3, k4 = cfg.reward_weights
  reward = sum(w * terms[n] for n, w in COMMAND_WEIGHTS.items()) + k3 * terms["r_Fs"] + k4 * terms["r_Km"]
  return reward, terms


VARIANTS = {"seed": seed, "matlab": matlab, "track": track, "onboard": onboard, "command": command}
# the onboard reward's terms that take the weight of a seed / track term (K1, K2, K5)
SHARES_WEIGHT = {"r_vh": "r_v", "r_wz": "r_yo", "r_vs": "r_vy"}


def weighted_term(term: str, names) -> Optional[str]:
  """The term among `names` (a variant's terms) that the weight of seed / track term `term` acts on:
  the onboard reward's term that shares its weight (SHARES_WEIGHT), else itself; None if neither.
  (The onboard reward with pay_on_path reports r_yo too, for its path kernel: K2 stays on r_wz.)"""
  shared = next((t for t, sh in SHARES_WEIGHT.items() if sh == term and t in names), None)
  return shared if shared is not None else (term if term in names else None)

# Stop targets (mean return of the last 100 episodes) that a walking policy reaches.
# seed: the most an episode can earn is K4 * sum(Ts/Tf) = 25 (walking exactly at
# v_target, on the line, at z_nom); 20 = 80% of it. The paper's 400 cannot be
# reached under its own reward. matlab: MathWorks stops at 190 for v ~ 0.45 m/s;
# at v_target-like speeds (0.2 m/s) a walking episode earns ~ 400*(0.2+0.0625-eps)
# ~ 90-100, so 80 is the reachable default.
# command: a step earns at most 1 + 0.5 + K4*Ts/Tf = 1.5625 (both commands tracked exactly, upright, at
# z_nom), an episode 625; 500 = 80 % of it.
DEFAULT_TARGET_RETURN = {"seed": 20.0, "matlab": 80.0, "track": 15.0, "onboard": 20.0, "command": 500.0}


def max_episode_return(cfg: EnvConfig) -> float:
  """Upper bound of one episode's seed return: only r_Km can be positive."""
  return cfg.reward_weights[3] * cfg.episode_steps * cfg.control_dt / cfg.episode_s


def compute(x: RewardInputs, cfg: EnvConfig) -> Tuple[jax.Array, Dict[str, jax.Array]]:
  return VARIANTS[cfg.reward](x, cfg)


def term_names(cfg: EnvConfig) -> frozenset:
  """The names of the terms `compute` reports under cfg's reward variant (traced, not run)."""
  z = jnp.zeros(())
  x = RewardInputs(v_x=z, y=z, z=z, pitch=z, prev_action=jnp.zeros(12), x=z, t=z, v_y=z, v_fwd=z,
                   v_side=z, w_z=z, yaw=z, cmd=jnp.zeros(3), v_z=z, roll=z, w_xy=z)
  return frozenset(jax.eval_shape(lambda: compute(x, cfg)[1]))
