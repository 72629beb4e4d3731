"""Observation builders: what the policy sees, term by term, for each kind of observation.

Two kinds (`EnvConfig.obs`):

* 'privileged' (the seed's): torso height, lateral offset, world quaternion, world linear
  velocity: a motion-capture view that no robot has onboard.
* 'onboard': only what a quadruped measures itself:

    gravity       3   R(q)^T (0, 0, -1): gravity projected into the torso frame, from the IMU's
                      orientation (MJCF `framequat` of the torso; unit vector)
    ang_vel       3   torso angular velocity in the torso frame (MJCF `gyro`, rad/s)
    joint_pos    12   joint encoders minus the standing pose (MJCF `jointpos`, rad)
    joint_vel    12   joint encoder velocities * 0.1 (MJCF `jointvel`, rad/s before scaling)
    prev_action  12   the policy's previous action, in [-1, 1] (the controller's own state)
    lin_vel_body  3   only with EnvConfig.observe_body_vel: R(q)^T v, a state estimator's
                      body-frame velocity (MJCF `velocimeter`; m/s)
    heading       2   only with EnvConfig.observe_heading: (cos, sin) of the torso's yaw relative
                      to the start, from the IMU's orientation (MJCF `framequat`; the Controller
                      zeroes it at its first reading; the packaged robots start at yaw 0)

  then, as in both kinds, the fault flags (EnvConfig.observe_fault: a fault detector's or a
  known fault's output), for the onboard kind with EnvConfig.observe_odometry the dead-reckoned
  path error (odometry, 2: x_hat - target_speed * t and y_hat, m, in the start's frame, where
  (x_hat, y_hat) sums control_dt * (R(q) v_est)_xy over the control steps since the start: the
  estimator's noisy body velocity integrated, as an odometer drifts), with EnvConfig.commands the
  velocity command (command, 3: vx, vy in m/s and yaw rate in rad/s, the torso's heading frame; in
  both kinds), and the history of the base terms above (EnvConfig.history).

The reward still reads privileged state (world velocity, height, lateral offset): it is a
training signal, never needed on the robot.

Each layout row is (name, size, scale, source): the source says how the term is read from
MuJoCo's qpos / qvel, and `SENSORS` which MJCF sensor gives it on a robot; policy.json records
both. The functions take `xp` (numpy or jax.numpy), so the MJX env and the native backend build
the same numbers from one definition. Imports numpy only.
"""
from __future__ import annotations

import types
from typing import Dict, List, Tuple

import numpy as np

JOINT_VEL_SCALE = 0.1
PRIVILEGED_BASE = 48   # height .. prev_action: what a privileged history stacks
GRAVITY_SOURCE = "R(qpos[3:7])^T [0, 0, -1]"
BODY_VEL_SOURCE = "R(qpos[3:7])^T qvel[0:3]"
HEADING_SOURCE = "(cos, sin) of yaw(qpos[3:7]) (ZYX), the start's yaw 0"
PATH_SOURCE = "qpos[0] - target_speed * time"
COMMAND_SOURCE = "the velocity command (vx m/s, vy m/s, yaw rate rad/s), torso heading frame"
ODOMETRY_SOURCE = ("(x_hat - target_speed * time, y_hat); (x_hat, y_hat) = sum over the control steps "
                   "after the first of control_dt * (R(qpos[3:7]) v_est)_xy, v_est = lin_vel_body as observed")

# the MJCF sensor that gives each term on a robot (None: the controller's own state, or no
# onboard sensor: a privileged term)
SENSORS = {
    "gravity": "framequat (torso); gravity = R(q)^T (0, 0, -1)",
    "quat": "framequat (torso)",
    "ang_vel": "gyro (torso)",
    "joint_pos": "jointpos (each action joint), minus home_joints",
    "joint_vel": "jointvel (each action joint)",
    "lin_vel_body": "velocimeter (torso), from a state estimator",
    "heading": "framequat (torso): its yaw minus the yaw at the controller's first reading",
    "odometry": ("velocimeter (torso) from a state estimator, rotated to the start's frame by framequat "
                 "(torso) and summed over the control steps (dead reckoning)"),
    "command": "the operator's joystick (vx, vy forward / left in m/s, yaw rate in rad/s)",
    "prev_action": None,
    "fault_free": "fault detector (mjx_quad.detect) or a known fault",
    "fault_locked": "fault detector (mjx_quad.detect) or a known fault",
    "history": None,
    "height": None, "lateral": None, "lin_vel": None, "path_error": None,
}
PRIVILEGED_TERMS = ("height", "lateral", "lin_vel", "path_error")


def history_source(base: int) -> str:
  return f"obs[0:{base}] of the previous H control steps, newest first; zeros before the first step"


def base_layout(cfg) -> List[Tuple[str, int, float, str]]:
  """The base terms (what a history stacks), in order."""
  joints = [("joint_pos", 12, 1.0, "qpos[jnt_qposadr[joints]] - home_joints"),
            ("joint_vel", 12, JOINT_VEL_SCALE, "qvel[jnt_dofadr[joints]]"),
            ("prev_action", 12, 1.0, "previous action")]
  if cfg.obs == "onboard":
    out = [("gravity", 3, 1.0, GRAVITY_SOURCE), ("ang_vel", 3, 1.0, "qvel[3:6]")] + joints
    if cfg.observe_body_vel:
      out.append(("lin_vel_body", 3, 1.0, BODY_VEL_SOURCE))
    if cfg.observe_heading:
      out.append(("heading", 2, 1.0, HEADING_SOURCE))
    return out
  return [("height", 1, 1.0, "qpos[2]"), ("lateral", 1, 1.0, "qpos[1]"),
          ("quat", 4, 1.0, "qpos[3:7]"), ("lin_vel", 3, 1.0, "qvel[0:3]"),
          ("ang_vel", 3, 1.0, "qvel[3:6]")] + joints


def base_size(cfg) -> int:
  return sum(size for _, size, _, _ in base_layout(cfg))


def layout(cfg) -> List[Tuple[str, int, float, str]]:
  """(name, size, scale, MuJoCo source) of each observation term, in order."""
  out = base_layout(cfg)
  if cfg.observe_fault:
    out += [("fault_free", 12, 1.0, "free & (time >= onset)"),
            ("fault_locked", 12, 1.0, "locked & (time >= onset)")]
  if cfg.observe_path:
    out.append(("path_error", 1, 1.0, PATH_SOURCE))
  if cfg.observe_odometry:
    out.append(("odometry", 2, 1.0, ODOMETRY_SOURCE))
  if cfg.commands is not None:
    out.append(("command", 3, 1.0, COMMAND_SOURCE))
  if cfg.history:
    out.append(("history", cfg.history * base_size(cfg), 1.0, history_source(base_size(cfg))))
  if critic_size(cfg):
    out.append((CRITIC_TERM, critic_size(cfg), 1.0, CRITIC_SOURCE))
  return out


def actor_layout(cfg) -> List[Tuple[str, int, float, str]]:
  """The terms the actor (and the exported policy) sees: all but the critic's."""
  return [t for t in layout(cfg) if t[0] != CRITIC_TERM]


CRITIC_TERM = "critic_privileged"
CRITIC_SOURCE = ("critic only (not in the exported policy): qpos[2], qpos[1], qpos[3:7], qvel[0:3], "
                 "qvel[3:6], joint pos - home, joint vel * 0.1 (noise-free), the active fault flags, "
                 "the path error, the domain-randomization draw (friction, mass scale, torso mass, "
                 "COM offset, motor strength, latency / 10 substeps)")
DR_CRITIC_SIZE = 1 + 1 + 1 + 3 + 12 + 1


def critic_size(cfg) -> int:
  """Size of the critic-only term (0 without an asymmetric critic)."""
  if cfg.critic_obs != "privileged":
    return 0
  return PRIVILEGED_BASE - 12 + 24 + 1 + (DR_CRITIC_SIZE if cfg.dr.enabled else 0)


def rotate_to_body(quat, v, xp=np):
  """R(q)^T v: a world-frame vector in the frame of the body with orientation q = (w, x, y, z)."""
  w, u = quat[..., :1], -quat[..., 1:4]  # the conjugate rotates world -> body
  t = 2.0 * xp.cross(u, v)
  return v + w * t + xp.cross(u, t)


def gravity(quat, xp=np):
  """Gravity's direction in the body frame, R(q)^T (0, 0, -1), from a unit quaternion."""
  return rotate_to_body(quat, xp.asarray([0.0, 0.0, -1.0], dtype=quat.dtype) * xp.ones_like(quat[..., :3]),
                        xp)


def yaw(quat, xp=np):
  """The yaw (ZYX) of a unit quaternion (w, x, y, z), rad."""
  w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
  return xp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rotate_to_world(quat, v, xp=np):
  """R(q) v: a body-frame vector in the world frame, for the body with orientation q = (w, x, y, z)."""
  w, u = quat[..., :1], quat[..., 1:4]
  t = 2.0 * xp.cross(u, v)
  return v + w * t + xp.cross(u, t)


def odometry_step(odo, quat, lin_vel_body, dt, xp=np):
  """Dead reckoning, one control step: odo + dt * (R(q) v_body)_xy (the start's frame is the world's:
  the packaged robots start at yaw 0; the Controller rotates by minus its first reading's yaw)."""
  return odo + dt * rotate_to_world(quat, lin_vel_body, xp)[..., :2]


def odometry_term(odo, target_speed, t, xp=np):
  """The odometry term: the dead-reckoned position against the reference path x = target_speed * t."""
  return xp.stack([odo[..., 0] - target_speed * t, odo[..., 1]], axis=-1)


def heading(quat, xp=np):
  """(cos, sin) of the yaw: the heading term, continuous through +-pi."""
  psi = yaw(quat, xp)
  return xp.stack([xp.cos(psi), xp.sin(psi)], axis=-1)


def measure(cfg, qpos, qvel, qadr, dadr, home, xp=np) -> Dict[str, object]:
  """The measured quantities the observation's base terms are made of, before noise and scaling.

  Keys match `mjx_quad.config.OBS_NOISE_SCALE` where a term is noisy on a robot."""
  m = {"joint_pos": qpos[qadr] - home, "joint_vel": qvel[dadr], "gyro": qvel[3:6]}
  if cfg.obs == "onboard":
    m["gravity"] = gravity(qpos[3:7], xp)
    if cfg.observe_body_vel:
      m["lin_vel"] = rotate_to_body(qpos[3:7], qvel[0:3], xp)
    if cfg.observe_heading:
      m["heading"] = heading(qpos[3:7], xp)
  else:
    m.update(height=qpos[2:3], lateral=qpos[1:2], quat=qpos[3:7], lin_vel=qvel[0:3])
  return m


_PRIVILEGED = types.SimpleNamespace(obs="privileged", observe_body_vel=False, observe_heading=False)


def privileged_state(qpos, qvel, qadr, dadr, home, xp=np) -> list:
  """The privileged kind's base terms but the previous action, noise-free (height, lateral offset,
  quaternion, world velocity, gyro, joint angles and scaled velocities): an asymmetric critic's."""
  return base_terms(_PRIVILEGED, measure(_PRIVILEGED, qpos, qvel, qadr, dadr, home, xp), None)[:-1]


def base_terms(cfg, m: Dict[str, object], prev_action) -> list:
  """The base terms' arrays, in `base_layout` order, from `measure`'s dict."""
  joints = [m["joint_pos"], m["joint_vel"] * JOINT_VEL_SCALE, prev_action]
  if cfg.obs == "onboard":
    return ([m["gravity"], m["gyro"]] + joints + ([m["lin_vel"]] if cfg.observe_body_vel else [])
            + ([m["heading"]] if cfg.observe_heading else []))
  return [m["height"], m["lateral"], m["quat"], m["lin_vel"], m["gyro"]] + joints
