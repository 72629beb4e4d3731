"""The native-MuJoCo backend: plain `mujoco.MjData` on the CPU (float64), written from
policy.json alone (its observation terms and sources, its action mapping): a sim-to-sim check
of the export, with the same inputs and trajectory dict as `eval_mjx.rollout_mjx`.

PD at every physics step with clipping; a free joint gets exactly 0 torque from onset; a
locked joint gets 0 motor torque and its `<joint>_lock` equality turned on
(`d.eq_active[i] = 1`, `m.eq_data[i, 0] = angle - m.qpos0[qposadr]`, on a per-run copy of
the MjModel).
"""
from __future__ import annotations

import copy
import math
import sys
from typing import Dict, List, Optional, Tuple

import numpy as np

from mjx_quad.sim import robot
from mjx_quad.evaluate.metrics import finish_trajectory, quat_to_rpy_np
from mjx_quad.evaluate.rollout_mjx import LoadedPolicy
from mjx_quad.deploy.export import PolicyError

BASE_OBS_SIZE = 48  # = env.BASE_OBS_SIZE (this module imports no jax): what a history stacks
PATH_SOURCE = "qpos[0] - target_speed * time"  # = env.PATH_SOURCE
HISTORY_SOURCE = "obs[0:48] of the previous H control steps, newest first; zeros before the first step"


# The observation terms this backend knows, by name, with the `source` policy.json must state.
NATIVE_SOURCES = {
    "height": "qpos[2]",
    "lateral": "qpos[1]",
    "quat": "qpos[3:7]",
    "lin_vel": "qvel[0:3]",
    "ang_vel": "qvel[3:6]",
    "joint_pos": "qpos[jnt_qposadr[joints]] - home_joints",
    "joint_vel": "qvel[jnt_dofadr[joints]]",
    "prev_action": "previous action",
    "fault_free": "free & (time >= onset)",
    "fault_locked": "locked & (time >= onset)",
    "path_error": PATH_SOURCE,
    "history": HISTORY_SOURCE,
}


class NativeRobot:
  """Everything the native backend needs, resolved from policy.json and the MJCF by name."""

  def __init__(self, lp: LoadedPolicy, model_path: Optional[str] = None):
    import mujoco
    meta = lp.meta
    self.lp = lp
    act = meta["action"]
    self.joints = list(act["joints"])
    if lp.env_config.robot is not None and model_path is None:
      # the same world QuadrupedEnv builds from the policy's robot spec (mjx_quad.sim.world)
      from mjx_quad.sim import world
      self.model, info, _ = world.load(lp.env_config)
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
    m = self.model
    self.mode = act["mode"]
    if self.mode not in ("pd", "torque"):
      raise PolicyError(f"policy {lp.path!r}: unknown action mode {self.mode!r}")
    self.home = np.asarray(act["home_joints"], np.float64)
    self.target_range = float(act["target_range_rad"])
    self.kp, self.kd, self.limit = float(act["kp"]), float(act["kd"]), float(act["torque_limit"])
    self.control_dt = float(meta["control_dt"])
    self.physics_dt = float(meta["physics_dt"])
    if abs(self.physics_dt - m.opt.timestep) > 1e-12:
      raise PolicyError(f"policy {lp.path!r} has physics_dt {self.physics_dt} but the model's "
                        f"timestep is {m.opt.timestep}")
    self.substeps = int(round(self.control_dt / self.physics_dt))
    self.fault_t_tol = 0.1 * self.physics_dt  # as QuadrupedEnv: onsets on the substep grid fire on time
    self.terms = []
    for t in meta["observation"]["terms"]:
      name, src = t["name"], t.get("source")
      if NATIVE_SOURCES.get(name) != src:
        raise PolicyError(f"policy {lp.path!r}: observation term {name!r} with source {src!r} is not "
                          f"supported by the native backend")
      self.terms.append((name, int(t["offset"]), int(t["size"]), float(t["scale"])))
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

  def obs(self, d, prev_action: np.ndarray, free_now: np.ndarray, locked_now: np.ndarray,
          history: Optional[np.ndarray] = None) -> np.ndarray:
    parts = {
        "height": lambda: d.qpos[2:3],
        "lateral": lambda: d.qpos[1:2],
        "quat": lambda: d.qpos[3:7],
        "lin_vel": lambda: d.qvel[0:3],
        "ang_vel": lambda: d.qvel[3:6],
        "joint_pos": lambda: d.qpos[self.qadr] - self.home,
        "joint_vel": lambda: d.qvel[self.dadr],
        "prev_action": lambda: prev_action,
        "fault_free": lambda: free_now.astype(np.float64),
        "fault_locked": lambda: locked_now.astype(np.float64),
        "path_error": lambda: d.qpos[0:1] - self.target_speed * d.time,
        "history": lambda: history.reshape(-1),
    }
    out = np.zeros(self.lp.policy.obs_size, np.float64)
    for name, off, size, scale in self.terms:
      out[off:off + size] = np.asarray(parts[name](), np.float64) * scale
    return out.astype(np.float32)

  def torque(self, d, a: np.ndarray) -> np.ndarray:
    if self.mode == "pd":
      q, dq = d.qpos[self.qadr], d.qvel[self.dadr]
      tau = self.kp * (self.home + a * self.target_range - q) - self.kd * dq
    else:
      tau = a * self.limit
    return np.clip(tau, -self.limit, self.limit)

  def fell(self, d) -> bool:
    if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
      return True
    r, p, _ = quat_to_rpy_np(d.qpos[3:7])
    return bool(d.qpos[2] < self.min_height or abs(r) > self.max_tilt or abs(p) > self.max_tilt)


def fault_dicts(fault) -> List[Dict[str, np.ndarray]]:
  """A batched FaultState -> one numpy dict of its fields per robot."""
  f = {k: np.asarray(getattr(fault, k)) for k in ("free", "locked", "onset_s", "lock_angle")}
  return [{k: v[b] for k, v in f.items()} for b in range(f["free"].shape[0])]


def rollout_native(lp: LoadedPolicy, keys: np.ndarray, fault, steps: int,
                   init_noise: Optional[float] = None, actions: Optional[np.ndarray] = None,
                   native: Optional[NativeRobot] = None) -> Dict[str, np.ndarray]:
  """Native-MuJoCo rollout of B robots (float64, CPU), same inputs and output as `rollout_mjx`.

  actions [B, T, 12]: scripted actions (open loop) instead of the policy.
  """
  import mujoco
  nr = native or NativeRobot(lp)
  noise = lp.env_config.init_noise if init_noise is None else float(init_noise)
  keys = np.asarray(keys)
  B = keys.shape[0]
  fault = fault_dicts(fault)
  models, datas = [], []
  for b in range(B):
    m = copy.deepcopy(nr.model)  # eq_data is a model field: one copy per robot
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, nr.key_home)
    d.qpos[:] = nr.initial_qpos(keys[b], noise)
    d.qvel[:] = 0.0
    d.time = 0.0
    d.eq_active[:] = 0
    models.append(m)
    datas.append(d)
  nj = len(nr.joints)
  prev = np.zeros((B, nj), np.float32)
  H = next((size // BASE_OBS_SIZE for name, _, size, _ in nr.terms if name == "history"), 0)
  hist = np.zeros((B, H, BASE_OBS_SIZE), np.float32)

  def rec(b):
    m, d = models[b], datas[b]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    return d.qpos.copy(), d.qvel.copy(), d.subtree_com[nr.torso].copy()

  out = {k: [] for k in ("qpos", "qvel", "com", "fell", "action")}
  for b in range(B):
    q, v, c = rec(b)
    out["qpos"].append([q]); out["qvel"].append([v]); out["com"].append([c])
    out["fell"].append([False]); out["action"].append([])
  for k in range(steps):
    if actions is None:
      obs = np.stack([nr.obs(datas[b], prev[b], *nr.active(fault[b], datas[b].time), hist[b])
                      for b in range(B)])
      a = lp.policy(obs)
      if H:  # this step's base observation becomes the newest history entry
        hist = np.concatenate([obs[:, None, :BASE_OBS_SIZE], hist[:, :-1]], axis=1)
    else:
      a = np.asarray(actions[:, k], np.float32)
    a = np.clip(np.nan_to_num(a), -1.0, 1.0).astype(np.float32)
    for b in range(B):
      m, d = models[b], datas[b]
      ab = a[b].astype(np.float64)
      for _ in range(nr.substeps):
        free_now, locked_now = nr.active(fault[b], d.time)
        newly = locked_now & (d.eq_active[nr.eq_id] == 0)
        for j in np.flatnonzero(newly):
          ang = fault[b]["lock_angle"][j]
          ang = d.qpos[nr.qadr[j]] if np.isnan(ang) else float(ang)
          m.eq_data[nr.eq_id[j], 0] = ang - m.qpos0[nr.qadr[j]]
          d.eq_active[nr.eq_id[j]] = 1
        tau = nr.torque(d, ab)
        tau[free_now | locked_now] = 0.0
        d.ctrl[:] = 0.0
        d.ctrl[nr.act_id] = tau
        mujoco.mj_step(m, d)
      q, v, c = rec(b)
      out["qpos"][b].append(q); out["qvel"][b].append(v); out["com"][b].append(c)
      out["fell"][b].append(nr.fell(d)); out["action"][b].append(a[b])
    prev = a
  traj = {k: np.asarray(v) for k, v in out.items()}
  traj["action"] = traj["action"].reshape(B, steps, nj)
  traj["joint_pos"] = traj["qpos"][..., nr.qadr]
  traj["joint_vel"] = traj["qvel"][..., nr.dadr]
  return finish_trajectory(traj, nr.control_dt)
