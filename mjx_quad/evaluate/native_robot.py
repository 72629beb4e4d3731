"""The native backend's robot: `NativeRobot`, everything `rollout_native` needs, resolved from
policy.json alone (its observation terms and sources, its action mapping) and the MJCF by name.

Observations: the privileged terms and the onboard ones (gravity, gyro, encoders, previous action,
body-frame velocity, heading, odometry, fault flags, a history of any base size), each read through
mjx_quad/sim/observation.py's `measure` with numpy, the same definition the MJX env uses; a term
whose source this backend does not know is a PolicyError. Torque: PD (or direct) with clipping,
under a perturbation's draw with its gain error and motor strength (mjx_quad/evaluate/perturb.py).
"""
from __future__ import annotations

import math
import sys
import types
from typing import Dict, Optional, Tuple

import numpy as np

from mjx_quad.sim import commands, observation, robot
from mjx_quad.evaluate import perturb
from mjx_quad.evaluate.metrics import quat_to_rpy_np
from mjx_quad.evaluate.rollout_mjx import LoadedPolicy
from mjx_quad.deploy.export import PolicyError

PATH_SOURCE = observation.PATH_SOURCE  # = env.PATH_SOURCE

# The observation terms this backend knows, by name, with the `source` policy.json must state
# ('history' is observation.history_source(base) for the policy's base size).
NATIVE_SOURCES = {
    "height": "qpos[2]", "lateral": "qpos[1]", "quat": "qpos[3:7]", "lin_vel": "qvel[0:3]",
    "ang_vel": "qvel[3:6]", "gravity": observation.GRAVITY_SOURCE, "lin_vel_body": observation.BODY_VEL_SOURCE,
    "heading": observation.HEADING_SOURCE, "odometry": observation.ODOMETRY_SOURCE,
    "command": observation.COMMAND_SOURCE,
    "joint_pos": "qpos[jnt_qposadr[joints]] - home_joints", "joint_vel": "qvel[jnt_dofadr[joints]]",
    "prev_action": "previous action", "fault_free": "free & (time >= onset)",
    "fault_locked": "locked & (time >= onset)", "path_error": PATH_SOURCE,
}
# base terms (what a history stacks) -> the key of observation.measure's dict
MEASURED = {"height": "height", "lateral": "lateral", "quat": "quat", "lin_vel": "lin_vel",
            "ang_vel": "gyro", "gravity": "gravity", "lin_vel_body": "lin_vel", "heading": "heading",
            "joint_pos": "joint_pos", "joint_vel": "joint_vel"}


def yawed(quat: np.ndarray, delta: float) -> np.ndarray:
  """The unit quaternion (w, x, y, z) `quat` turned by `delta` rad about the world z axis: q_z(delta) * quat."""
  c, s = np.cos(delta / 2.0), np.sin(delta / 2.0)
  w, x, y, z = quat
  return np.array([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w])


class NativeRobot:
  """Everything the native backend needs, resolved from policy.json and the MJCF by name."""

  def __init__(self, lp: LoadedPolicy, model_path: Optional[str] = None):
    import mujoco
    meta = lp.meta
    self.lp = lp
    act = meta["action"]
    self.joints = list(act["joints"])
    self.world = None
    if lp.env_config.robot is not None and model_path is None:
      # the same world QuadrupedEnv builds from the policy's robot spec (mjx_quad.sim.world)
      from mjx_quad.sim import world
      self.model, info, self.world = world.load(lp.env_config)
      self.qadr, self.dadr = np.asarray(info.qpos_adr), np.asarray(info.dof_adr)
      self.act_id, self.eq_id = np.asarray(info.actuator_id), np.asarray(info.lock_eq_id)
      self.torso, self.key_home = int(info.torso_id), int(info.home_key_id)
      path = info.model_path
    else:
      path = model_path or lp.env_config.model_path or robot.DEFAULT_MODEL
      self.model = robot.load_model(path)
      want = (meta.get("model") or {}).get("sha256")
      if want and want != robot.file_sha256(path):
        print(f"warning: model {path!r} differs from the one the policy was exported with "
              f"(sha256 {want[:12]}...)", file=sys.stderr)
      m = self.model
      jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.joints]
      if min(jid) < 0:
        raise PolicyError(f"policy joints {self.joints} not all in model {path!r}")
      self.qadr = np.asarray(m.jnt_qposadr[jid])
      self.dadr = np.asarray(m.jnt_dofadr[jid])
      self.act_id = np.asarray([[a for a in range(m.nu) if m.actuator_trnid[a, 0] == j][0] for j in jid])
      self.eq_id = np.asarray([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"{n}_lock")
                               for n in self.joints])
      self.torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.TORSO_BODY)
      self.key_home = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, robot.HOME_KEY)
    self.model_path = path
    m = self.model
    self.mode = act["mode"]
    if self.mode not in ("pd", "torque"):
      raise PolicyError(f"policy {lp.path!r}: unknown action mode {self.mode!r}")
    self.home = np.asarray(act["home_joints"], np.float64)
    self.target_range = float(act["target_range_rad"])
    self.kp, self.kd = float(act["kp"]), float(act["kd"])
    self.limit = np.asarray(act["torque_limit"], np.float64)  # one number, or one per joint
    self.torque_speed = act.get("torque_speed")
    self.control_dt = float(meta["control_dt"])
    self.physics_dt = float(meta["physics_dt"])
    if abs(self.physics_dt - m.opt.timestep) > 1e-12:
      raise PolicyError(f"policy {lp.path!r} has physics_dt {self.physics_dt} but the model's "
                        f"timestep is {m.opt.timestep}")
    self.substeps = int(round(self.control_dt / self.physics_dt))
    self.fault_t_tol = 0.1 * self.physics_dt  # as QuadrupedEnv: onsets on the substep grid fire on time
    terms = [(t["name"], int(t["offset"]), int(t["size"]), float(t["scale"]), t.get("source"))
             for t in meta["observation"]["terms"]]
    # the base terms (what a history stacks) lead the observation: obs[0:base]
    self.base = sum(size for name, _, size, _, _ in terms if name in MEASURED or name == "prev_action")
    self.terms = []
    for name, off, size, scale, src in terms:
      want = observation.history_source(self.base) if name == "history" else NATIVE_SOURCES.get(name)
      if want != src or (name == "history" and size % self.base):
        raise PolicyError(f"policy {lp.path!r}: observation term {name!r} with source {src!r} is not "
                          f"supported by the native backend")
      if (name in MEASURED or name == "prev_action") and off + size > self.base:
        raise PolicyError(f"policy {lp.path!r}: base term {name!r} at offset {off} lies past the "
                          f"first {self.base} numbers, which a history stacks")
      self.terms.append((name, off, size, scale))
    names = [t[0] for t in self.terms]
    # what observation.measure computes: the onboard kind has gravity, the privileged the quaternion
    self.obs_kind = types.SimpleNamespace(obs="onboard" if "gravity" in names else "privileged",
                                          observe_body_vel="lin_vel_body" in names,
                                          observe_heading="heading" in names)
    self.observes_odometry = "odometry" in names
    # a command policy walks its schedule (straight ahead at target_speed unless one is named)
    cmds = commands.straight_ahead(lp.env_config).commands
    self.schedule = cmds.schedule if cmds is not None else None
    self.history = next((size // self.base for name, _, size, _ in self.terms if name == "history"), 0)
    cfg = lp.env_config
    self.target_speed = cfg.target_speed
    self.min_height = cfg.min_height
    self.max_tilt = math.radians(cfg.max_tilt_deg)

  def initial_qpos(self, key, init_noise: float) -> np.ndarray:
    """The start pose QuadrupedEnv.reset draws from `key`: home keyframe + uniform joint noise."""
    import jax
    _, k_q, _ = jax.random.split(key, 3)
    noise = init_noise * jax.random.uniform(k_q, (len(self.joints),), minval=-1.0, maxval=1.0)
    q = np.array(self.model.key_qpos[self.key_home], np.float64)
    q[self.qadr] = (q[self.qadr].astype(np.float32) + np.asarray(noise, np.float32))
    return q

  def active(self, fault_b: Dict[str, np.ndarray], t: float) -> Tuple[np.ndarray, np.ndarray]:
    """(free_now, locked_now) of one robot's fault (numpy dict of FaultState fields) at time t."""
    on = t + self.fault_t_tol >= fault_b["onset_s"]
    return fault_b["free"] & on, fault_b["locked"] & on

  def measure(self, d, noise=None, gyro_bias: float = 0.0) -> Dict[str, np.ndarray]:
    """What the sensors read in MjData `d` (observation.measure); noise (DRConfig, numpy Generator):
    sensor noise on the measured quantities before scaling (perturb.add_noise); gyro_bias (rad/s,
    signed): the gyro's body-z reading is off by it, and the heading's yaw by gyro_bias * d.time
    (perturb.Perturbation.gyro_bias)."""
    m = observation.measure(self.obs_kind, d.qpos, d.qvel, self.qadr, self.dadr, self.home, np)
    if gyro_bias:
      m["gyro"] = m["gyro"] + np.array([0.0, 0.0, gyro_bias])
      if "heading" in m:
        m["heading"] = observation.heading(self.imu_quat(d, gyro_bias), np)
    return m if noise is None else perturb.add_noise(noise[0], noise[1], m)

  @staticmethod
  def imu_quat(d, gyro_bias: float = 0.0) -> np.ndarray:
    """The orientation the IMU reports in MjData `d`: the torso's quaternion, turned about world z by
    the yaw its gyro bias (rad/s, signed) has integrated since the start (gyro_bias * d.time)."""
    return yawed(d.qpos[3:7], gyro_bias * d.time) if gyro_bias else d.qpos[3:7]

  def obs(self, d, prev_action: np.ndarray, free_now: np.ndarray, locked_now: np.ndarray,
          history: Optional[np.ndarray] = None, noise=None, odo: Optional[np.ndarray] = None,
          m: Optional[Dict[str, np.ndarray]] = None) -> np.ndarray:
    """The policy's observation of MjData `d` from `m` (default: `measure(d, noise)`); odo: the
    odometer's (x_hat, y_hat) for a policy that observes it (observation.odometry_step)."""
    m = self.measure(d, noise) if m is None else m
    parts = {
        "prev_action": lambda: prev_action,
        "fault_free": lambda: free_now.astype(np.float64),
        "fault_locked": lambda: locked_now.astype(np.float64),
        "path_error": lambda: d.qpos[0:1] - self.target_speed * d.time,
        "history": lambda: history.reshape(-1),
        "odometry": lambda: observation.odometry_term(odo, self.target_speed, d.time),
        "command": lambda: commands.schedule_at(self.schedule, d.time, np),
    }
    out = np.zeros(self.lp.policy.obs_size, np.float64)
    for name, off, size, scale in self.terms:
      x = m[MEASURED[name]] if name in MEASURED else parts[name]()
      out[off:off + size] = np.asarray(x, np.float64) * scale
    return out.astype(np.float32)

  def torque(self, d, a: np.ndarray, draw: Optional[dict] = None) -> np.ndarray:
    """Motor torque of action `a`: PD (or direct), clipped; under a draw the gains carry their
    error and the motor its strength (tau = strength * clip(PD))."""
    kp, kd = (self.kp, self.kd) if draw is None else (self.kp * draw["kp_scale"], self.kd * draw["kd_scale"])
    if self.mode == "pd":
      q, dq = d.qpos[self.qadr], d.qvel[self.dadr]
      tau = kp * (self.home + a * self.target_range - q) - kd * dq
    else:
      tau = a * self.limit
    limit = self.limit
    if self.torque_speed:  # as QuadrupedEnv.torque: the limit falls from w_knee to 0 at w_max
      knee, top = self.torque_speed
      limit = limit * np.clip((top - np.abs(d.qvel[self.dadr])) / (top - knee), 0.0, 1.0)
    tau = np.clip(tau, -limit, limit)
    return tau if draw is None else tau * draw["motor_strength"]

  def fell(self, d) -> bool:
    if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
      return True
    r, p, _ = quat_to_rpy_np(d.qpos[3:7])
    return bool(d.qpos[2] < self.min_height or abs(r) > self.max_tilt or abs(p) > self.max_tilt)
