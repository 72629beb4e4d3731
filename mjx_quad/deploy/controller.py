"""The deploy runtime: raw onboard sensor readings -> joint position targets and PD gains.

`Controller(policy_dir, joint_names)` runs an exported policy (policy.json + actor.npz) on a
robot at its control rate (policy.json's control_dt, 25 ms). Each `step` takes what the robot
measures, in the robot SDK's joint order, and returns a `Command` for the motor drivers:

    tau = clip(kp * (target - q) - kd * dq + tau_ff, -torque_limit, torque_limit)

applied by the drivers (or by you) at the physics / motor rate until the next step. It builds
the observation exactly as the training env does (mjx_quad/sim/observation.py defines each term;
policy.json records them): gravity R(q)^T (0, 0, -1) from the IMU quaternion (w, x, y, z), or the
projected gravity itself; gyro (rad/s, torso frame); joint encoders minus the standing pose;
joint velocities times policy.json's scale; the previous action; the fault flags; an optional
body-frame velocity estimate; an optional heading (cos, sin of the IMU's yaw minus its yaw at the
first step after `reset()`, so the robot's start heading is 0 as in training); an optional odometry
(the body velocity estimate rotated into the start's frame and summed at the control rate since
`reset()`, against the reference path x = target_speed * t); and the history of these base terms (newest first, zeros before
the first step). It keeps that history and the previous action itself; `reset()` starts an
episode. The observation normaliser and its clip are the policy's (`export.load_policy`).

Numpy only: nothing here imports jax, mujoco or the simulator. Every bad input (a wrong length,
NaN/inf, joint names unlike policy.json's, a policy term no onboard sensor gives) raises a
`ControllerError` with a one-line message naming what is wrong. docs/deploy.md shows the loop.
"""
from __future__ import annotations

import warnings
from typing import Dict, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from mjx_quad.deploy import export, policy_layout
from mjx_quad.deploy.policy_layout import BASE_TERMS, FLAG_TERMS, ControllerError  # noqa: F401  (re-exported)

FAULT_KINDS = ("free", "locked")


class Command(NamedTuple):
  """What the motor drivers get, per joint in the SDK's order (`Controller.joint_names`)."""
  target: np.ndarray        # joint position targets, absolute (rad)
  kp: np.ndarray            # N*m/rad
  kd: np.ndarray            # N*m*s/rad
  torque_limit: np.ndarray  # |tau| <= this (N*m)
  tau_ff: np.ndarray        # feed-forward torque (N*m): 0 for a PD policy
  action: np.ndarray        # the policy's action in [-1, 1]


class Controller:
  """One robot's policy at the control rate; see the module docstring and docs/deploy.md."""

  def __init__(self, policy_dir: str, joint_names: Optional[Sequence[str]] = None):
    try:
      self.policy = export.load_policy(policy_dir)
    except export.PolicyError as e:
      raise ControllerError(str(e)) from None
    meta = self.policy.meta
    act = meta["action"]
    self.policy_joints = tuple(act["joints"])
    n = self.n = len(self.policy_joints)
    model = tuple((meta.get("robot") or {}).get("model_joints") or self.policy_joints)
    self.joint_names, self._to_policy = policy_layout.joint_order(joint_names, self.policy_joints, model)
    self._to_sdk = np.argsort(self._to_policy)
    self.control_dt = float(meta.get("control_dt", 0.025))
    # the forward speed the policy was trained to walk at: the odometry term's reference path
    self.target_speed = float((meta.get("env_config") or {}).get("target_speed", 0.2))
    cmds = (meta.get("env_config") or {}).get("commands") or {}  # the trained command ranges
    self._cmd_range = [tuple(cmds.get(k) or (-np.inf, np.inf)) for k in ("vx", "vy", "yaw_rate")]
    self.mode = act.get("mode", "pd")
    if self.mode not in ("pd", "torque"):
      raise ControllerError(f"policy.json action.mode {self.mode!r} is neither 'pd' nor 'torque'")
    self._home = np.asarray(act["home_joints"], np.float64)
    self._range = float(act["target_range_rad"])
    limit = policy_layout.per_joint("torque_limit", act["torque_limit"], n)
    self._limit = limit[self._to_sdk]
    if self.mode == "pd":
      self._kp = policy_layout.per_joint("kp", act["kp"], n)[self._to_sdk]
      self._kd = policy_layout.per_joint("kd", act["kd"], n)[self._to_sdk]
    else:  # direct torque: tau = a * limit, no PD
      self._kp = self._kd = np.zeros(n)
    self._limit_policy = limit
    self._zeros = np.zeros(n)
    for a in (self._kp, self._kd, self._limit, self._zeros):
      a.flags.writeable = False
    p = policy_layout.plan(meta["observation"], n)
    self.obs_size, self.terms, self._scale, self.base_size, self.history_steps = p
    self.observes_fault = "fault_free" in self.terms
    self.observes_body_vel = "lin_vel_body" in self.terms
    self.observes_heading = "heading" in self.terms
    self.observes_odometry = "odometry" in self.terms
    self.observes_command = "command" in self.terms
    self.reset()

  # ----- episode state ------------------------------------------------------
  def reset(self) -> None:
    """A new episode: previous action and history to zeros (as the env's reset)."""
    self.prev_action = np.zeros(self.n)             # policy order
    self._history = np.zeros((self.history_steps, self.base_size))
    self.obs = np.zeros(self.obs_size)              # the last observation (raw, policy layout)
    self.steps = 0
    self.yaw0 = None                                # the heading's zero: the first reading's yaw
    self.odo = np.zeros(2)                          # the odometer (x_hat, y_hat), m, start frame

  @property
  def policy_index(self) -> np.ndarray:
    """x_policy = x_sdk[policy_index]: an SDK-order array in policy.json's joint order (what
    mjx_quad.detect's Detector takes, with `prev_action`)."""
    return self._to_policy.copy()

  def term(self, name: str) -> np.ndarray:
    """The last observation's term `name` (raw, as the policy saw it before normalisation)."""
    if name not in self.terms:
      raise ControllerError(f"policy has no observation term {name!r}; it has {', '.join(self.terms)}")
    return self.obs[self.terms[name]]

  def fault_flags(self, faults: Dict[str, str]) -> Tuple[np.ndarray, np.ndarray]:
    """{joint name: 'free' | 'locked'} (a known fault, or mjx_quad.detect's detections so far)
    -> (fault_free, fault_locked), 0/1 per joint in the SDK's order, for `step`."""
    free, locked = np.zeros(self.n), np.zeros(self.n)
    for joint, kind in faults.items():
      if joint in self.joint_names:
        i = self.joint_names.index(joint)
      elif joint in self.policy_joints:
        i = int(self._to_policy[self.policy_joints.index(joint)])
      else:
        raise ControllerError(f"unknown joint {joint!r} in the faults; joints: {', '.join(self.joint_names)}")
      if kind not in FAULT_KINDS:
        raise ControllerError(f"fault kind of {joint!r} must be 'free' or 'locked', got {kind!r}")
      (free if kind == "free" else locked)[i] = 1.0
    return free, locked

  # ----- one control step ---------------------------------------------------
  def _vec(self, name: str, x, joints: bool = False, n: int = 3) -> np.ndarray:
    try:
      a = np.asarray(x, np.float64)
    except (TypeError, ValueError):
      raise ControllerError(f"{name} must be numbers, got {type(x).__name__}") from None
    n = self.n if joints else n
    if a.shape != (n,):
      raise ControllerError(f"{name} must have {n} values, got shape {a.shape}")
    ok = np.isfinite(a)
    if not ok.all():
      bad = np.flatnonzero(~ok)
      where = [self.joint_names[i] for i in bad] if joints else [str(i) for i in bad]
      raise ControllerError(f"{name} is not finite at {', '.join(where)}: {a[bad].tolist()}")
    return a

  def _gravity(self, quat, gravity) -> np.ndarray:
    if (quat is None) == (gravity is None):
      raise ControllerError("pass exactly one of quat (IMU orientation, w x y z) and gravity (projected)")
    if gravity is not None:
      g = self._vec("gravity", gravity)
      norm = float(np.sqrt(g @ g))
      if not 0.5 < norm < 1.5:
        raise ControllerError(f"gravity must be the unit vector of gravity's direction in the torso frame "
                              f"((0, 0, -1) when level), got norm {norm:.3g}")
      return g
    q = self._vec("quat", quat, n=4)
    norm = float(np.sqrt(q @ q))
    if not 0.9 < norm < 1.1:
      raise ControllerError(f"quat must be a unit quaternion (w, x, y, z), got norm {norm:.3g}")
    w, x, y, z = q / norm
    # R(q)^T (0, 0, -1) = -(the third row of R(q))
    return np.array([2.0 * (w * y - x * z), -2.0 * (w * x + y * z), 2.0 * (x * x + y * y) - 1.0])

  def _command(self, x) -> np.ndarray:
    c = self._vec("command", x)
    lo, hi = np.array([r[0] for r in self._cmd_range]), np.array([r[1] for r in self._cmd_range])
    out = np.clip(c, lo, hi)
    for i in np.flatnonzero(out != c):
      name = ("vx", "vy", "yaw_rate")[i]
      warnings.warn(f"command {name} {c[i]:g} is outside the trained range [{lo[i]:g}, {hi[i]:g}]: "
                    f"clipped to {out[i]:g}", stacklevel=3)
    return out

  def _flags(self, name: str, x) -> np.ndarray:
    if x is None:
      return self._zeros  # no fault known
    f = self._vec(name, x, joints=True)
    if f.min() < 0.0 or f.max() > 1.0:
      raise ControllerError(f"{name} must be flags in [0, 1], got {f.tolist()}")
    return f[self._to_policy]

  def step(self, *, joint_pos, joint_vel, gyro, quat=None, gravity=None, fault_free=None,
           fault_locked=None, body_vel=None, command=None) -> Command:
    """One control step from the readings of now (SDK joint order; see the module docstring).

    joint_pos, joint_vel: absolute encoder angles (rad) and velocities (rad/s); gyro: torso
    angular velocity in the torso frame (rad/s); quat: IMU orientation (w, x, y, z), body to
    world; or gravity: gravity's unit direction in the torso frame; fault_free, fault_locked:
    0/1 per joint (default: no fault known); body_vel: the torso's velocity in the torso frame
    (m/s) from a state estimator, for a policy that observes it; command: the joystick (vx, vy m/s,
    yaw rate rad/s, heading frame) for a policy that follows one (outside the trained ranges it is
    clipped to them, with a warning that names the value)."""
    if (self.observes_heading or self.observes_odometry) and quat is None:
      raise ControllerError(f"policy observes the {'heading' if self.observes_heading else 'odometry'} "
                            f"(relative to the start's yaw): pass quat, not gravity")
    g = self._gravity(quat, gravity)
    w = self._vec("gyro", gyro)
    q = self._vec("joint_pos", joint_pos, joints=True)[self._to_policy]
    dq = self._vec("joint_vel", joint_vel, joints=True)[self._to_policy]
    if not self.observes_fault and (fault_free is not None or fault_locked is not None):
      raise ControllerError("policy does not observe fault flags: do not pass fault_free / fault_locked")
    if (body_vel is not None) != self.observes_body_vel:
      raise ControllerError("policy observes the body velocity (lin_vel_body): pass body_vel"
                            if self.observes_body_vel else
                            "policy does not observe the body velocity: do not pass body_vel")
    obs, t, s = np.empty(self.obs_size), self.terms, self._scale
    obs[t["gravity"]] = g * s["gravity"]
    obs[t["ang_vel"]] = w * s["ang_vel"]
    obs[t["joint_pos"]] = (q - self._home) * s["joint_pos"]
    obs[t["joint_vel"]] = dq * s["joint_vel"]
    obs[t["prev_action"]] = self.prev_action * s["prev_action"]
    if self.observes_body_vel:
      obs[t["lin_vel_body"]] = self._vec("body_vel", body_vel) * s["lin_vel_body"]
    yaw0, odo = self.yaw0, self.odo
    if self.observes_heading or self.observes_odometry:  # the zero is kept once the step is accepted
      wq, xq, yq, zq = np.asarray(quat, np.float64) / np.linalg.norm(quat)
      psi = np.arctan2(2.0 * (wq * zq + xq * yq), 1.0 - 2.0 * (yq * yq + zq * zq))
      yaw0 = psi if yaw0 is None else yaw0
    if self.observes_heading:
      obs[t["heading"]] = np.array([np.cos(psi - yaw0), np.sin(psi - yaw0)]) * s["heading"]
    if self.observes_odometry:  # dead reckoning: R_z(-yaw0) R(q) v_est, summed after the first step
      if self.steps:
        v = np.asarray(body_vel, np.float64)
        u = np.array([xq, yq, zq])
        tv = 2.0 * np.cross(u, v)
        vw = v + wq * tv + np.cross(u, tv)  # R(q) v
        c, sn = np.cos(yaw0), np.sin(yaw0)
        odo = odo + self.control_dt * np.array([c * vw[0] + sn * vw[1], c * vw[1] - sn * vw[0]])
      obs[t["odometry"]] = np.array([odo[0] - self.target_speed * self.steps * self.control_dt,
                                     odo[1]]) * s["odometry"]
    if (command is not None) != self.observes_command:
      raise ControllerError("policy follows velocity commands: pass command (vx, vy, yaw rate)"
                            if self.observes_command else "policy does not follow velocity commands: "
                            "do not pass command")
    if self.observes_command:
      obs[t["command"]] = self._command(command) * s["command"]
    if self.observes_fault:
      free, locked = self._flags("fault_free", fault_free), self._flags("fault_locked", fault_locked)
      both = np.flatnonzero((free > 0) & (locked > 0))
      if both.size:
        raise ControllerError(f"joint {self.policy_joints[both[0]]} is flagged both free and locked")
      obs[t["fault_free"]] = free * s["fault_free"]
      obs[t["fault_locked"]] = locked * s["fault_locked"]
    if self.history_steps:
      obs[t["history"]] = self._history.reshape(-1) * s["history"]
      self._history[1:] = self._history[:-1]
      self._history[0] = obs[:self.base_size]
    a = np.clip(np.asarray(self.policy(obs), np.float64), -1.0, 1.0)  # as the env: clipped,
    a[np.isnan(a)] = 0.0                                                # NaN -> 0
    self.obs, self.prev_action, self.yaw0, self.odo = obs, a, yaw0, odo
    self.steps += 1
    if self.mode == "pd":
      target, tau_ff = (self._home + a * self._range)[self._to_sdk], self._zeros
    else:
      target, tau_ff = q[self._to_sdk], (a * self._limit_policy)[self._to_sdk]
    return Command(target, self._kp, self._kd, self._limit, tau_ff, a[self._to_sdk])
