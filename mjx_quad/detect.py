"""Joint fault detector: which joint failed, how (free-swinging or locked) and when.

Numpy only (no jax): it runs on the robot computer beside `export.load_policy`. Streaming: call
`Detector.update(action, q, dq, t)` once per control step (25 ms) with the action the policy has
just chosen (in [-1, 1], mapped to the PD target as policy.json's `action` block says) and the
joint angles / velocities measured at time t. `detect_trajectory` runs it over a recorded
trajectory (evaluation.py's dict: joint_pos, joint_vel [T+1, 12], action [T, 12]).

Model (per joint j, the healthy hypothesis): over the last control step the motor applied
    tau = clip(kp (target - q) - kd dq, -limit, limit)      at every physics substep
to a joint of effective inertia I_j (armature + links, fixed base) with viscous damping b. The
detector integrates this one-joint model over the substeps from the previous sample, under the
previous step's target, and compares the predicted end velocity with the measured one:

    r_j = (dq_j - dq_pred_j) / s_j          s_j: residual scale of joint j in healthy walking

The residual is small for a healthy joint (the PD loop is stiff: it dominates what the joint
does within 25 ms, the rest is load from the body and the ground) and large for a failed joint:
its motor torque is missing (free), or the joint does not move at all (locked).

  * free: a CUSUM of the residual, g = max(0, g + |r| - drift), alarms at g >= free_threshold
    while the joint still moves (|dq| > still_vel): a free joint keeps moving, off its command.
  * locked: the joint has been still (|dq| < still_vel and |dq_k - dq_{k-1}| small) for
    lock_steps control steps in a row, while the model said it should move (sum of |r| over the
    still run >= lock_threshold), or for lock_steps_long steps whatever the command.

Both need several control steps of evidence (persistence), so healthy walking (loads, impacts,
a joint that turns around) gives no alarm; the thresholds were set on rollouts of
policies/random_faults (benchmarks/detector.py; numbers in docs/detector.md). A detection is
reported once per joint (latched); other joints stay monitored (several faults).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

JOINT_NAMES = ("FR_abd", "FR_hip", "FR_knee", "FL_abd", "FL_hip", "FL_knee",
               "RR_abd", "RR_hip", "RR_knee", "RL_abd", "RL_hip", "RL_knee")
KINDS = ("free", "locked")

# our robot (models/quadruped.xml): diagonal of the joint-space inertia at the home pose with the
# torso fixed (mj_fullM, armature 0.01 included) and the joint damping
_INERTIA = (0.0308, 0.0263, 0.0130) * 4
_DAMPING = 0.3
# `calibrate(margin=1.2)` on healthy walking of policies/random_faults (native MuJoCo, seed 1 of
# benchmarks/detector.py: 16 healthy 10 s episodes + the 96 fault episodes before their onsets,
# 0.12 robot-hours): residual scales = 99th percentile of |dq - dq_pred| (rad/s) and |q - q_pred|
# (rad) per joint, free thresholds = 1.2 x the largest healthy CUSUM per joint
_SCALE = (5.167, 7.815, 13.35, 5.876, 8.825, 17.72, 4.904, 8.512, 2.782, 4.358, 8.052, 11.44)
_SCALE_POS = (0.09568, 0.1585, 0.2785, 0.09378, 0.1594, 0.3797, 0.1086, 0.1628, 0.05948, 0.1019,
              0.1655, 0.2633)
_FREE_THRESHOLD = (2.583, 1.689, 1.842, 2.052, 1.638, 0.9439, 3.262, 1.175, 1.896, 2.626, 2.736,
                   1.876)


@dataclasses.dataclass(frozen=True)
class DetectorConfig:
  inertia: Sequence[float] = _INERTIA     # I_j, kg m^2
  damping: Sequence[float] = (_DAMPING,) * 12
  scale: Sequence[float] = _SCALE         # velocity residual scale per joint, rad/s
  scale_pos: Sequence[float] = _SCALE_POS  # angle residual scale per joint, rad
  pos_weight: float = 1.0                 # weight of the angle residual against the velocity one
  drift: float = 0.5                      # CUSUM drift, in units of the normalised residual
  free_threshold: Sequence[float] = _FREE_THRESHOLD  # CUSUM alarm level per joint
  still_vel: float = 0.3                  # rad/s: a joint slower than this is "still"
  still_dvel: float = 0.3                 # rad/s: |dq_k - dq_{k-1}| of a still joint
  lock_steps: int = 2                     # still this many steps in a row ...
  lock_threshold: float = 2.0             # ... while the model predicted motion (sum of r)
  lock_steps_long: int = 7                # ... or this many steps whatever the command
  warmup_steps: int = 4                   # steps after the first sample with no statistics (the
                                          # robot settles from its start pose)


@dataclasses.dataclass(frozen=True)
class Detection:
  joint: int            # 0..11, JOINT_NAMES order (policy.json's action.joints)
  kind: str             # "free" | "locked"
  t_detect: float       # time (s) of the sample at which the alarm fired
  joint_name: str = ""
  score: float = 0.0    # the statistic at the alarm, divided by its threshold

  def as_dict(self) -> Dict[str, Any]:
    return dataclasses.asdict(self)


class ActionMap:
  """policy.json's action -> PD target mapping and PD law (mode 'pd' only)."""

  def __init__(self, meta: Dict[str, Any]):
    act = meta["action"] if "action" in meta else meta
    mode = act.get("mode", "pd")
    if mode != "pd":
      raise ValueError(f"the detector needs PD control (action.mode 'pd'), got {mode!r}")
    self.joints = tuple(act.get("joints", JOINT_NAMES))
    self.home = np.asarray(act["home_joints"], np.float64)
    self.target_range = float(act["target_range_rad"])
    self.kp, self.kd, self.limit = float(act["kp"]), float(act["kd"]), float(act["torque_limit"])
    self.control_dt = float(meta.get("control_dt", 0.025))
    self.physics_dt = float(meta.get("physics_dt", 0.005))
    self.substeps = max(1, int(round(self.control_dt / self.physics_dt)))

  def target(self, action: np.ndarray) -> np.ndarray:
    a = np.clip(np.nan_to_num(np.asarray(action, np.float64)), -1.0, 1.0)
    return self.home + a * self.target_range


def predict(amap: ActionMap, cfg: DetectorConfig, q: np.ndarray, dq: np.ndarray,
            target: np.ndarray):
  """End-of-step (angle, velocity) of the healthy one-joint model (substeps of semi-implicit Euler,
  as the simulator integrates), from (q, dq) under a fixed PD target. Works on [..., 12] arrays."""
  inertia = np.asarray(cfg.inertia, np.float64)
  damping = np.asarray(cfg.damping, np.float64)
  h = amap.physics_dt
  q = np.array(q, np.float64)
  v = np.array(dq, np.float64)
  for _ in range(amap.substeps):
    tau = np.clip(amap.kp * (target - q) - amap.kd * v, -amap.limit, amap.limit)
    v = v + h * (tau - damping * v) / inertia
    q = q + h * v
  return q, v


def residual(amap: ActionMap, cfg: DetectorConfig, q0, dq0, target, q, dq) -> np.ndarray:
  """Normalised healthy-model residual of one step (or [..., 12] of many):
  (|dq - dq_pred| / scale_vel + pos_weight |q - q_pred| / scale_pos) / (1 + pos_weight)."""
  qp, vp = predict(amap, cfg, q0, dq0, target)
  w = cfg.pos_weight
  r = (np.abs(dq - vp) / np.asarray(cfg.scale) + w * np.abs(q - qp) / np.asarray(cfg.scale_pos)) / (1 + w)
  return np.where(np.isfinite(r), r, 0.0)


class Detector:
  """Streaming detector; `update` once per control step, in time order."""

  def __init__(self, meta: Dict[str, Any], config: DetectorConfig = DetectorConfig()):
    self.amap = ActionMap(meta)
    self.config = config
    n = len(self.amap.joints)
    if n != 12 or any(len(x) != n for x in (config.inertia, config.damping, config.scale,
                                            config.scale_pos, config.free_threshold)):
      raise ValueError("the detector config needs 12 values per joint parameter")
    self._free_thr = np.asarray(config.free_threshold, np.float64)
    self.reset()

  def reset(self) -> None:
    n = len(self.amap.joints)
    self._prev = None  # (q, dq, target) of the previous sample
    self.steps = 0     # samples seen
    self.g_free = np.zeros(n)
    self.still_run = np.zeros(n, np.int64)
    self.still_resid = np.zeros(n)
    self.detected = np.zeros(n, bool)
    self.detections: List[Detection] = []
    self.last_residual = np.zeros(n)

  def update(self, action: Optional[np.ndarray], q: np.ndarray, dq: np.ndarray, t: float
             ) -> Optional[Detection]:
    """Feeds the sample at time t: joint angles q [12], velocities dq [12] (rad, rad/s) and the
    action chosen at t (applied until the next sample; None at the end of a record). Returns the
    new Detection when a joint's alarm fires at this sample (the strongest, if several), else None."""
    cfg = self.config
    q = np.asarray(q, np.float64)
    dq = np.asarray(dq, np.float64)
    new = None
    self.steps += 1
    if self._prev is not None and self.steps > cfg.warmup_steps + 1:
      q0, dq0, u = self._prev
      r = residual(self.amap, cfg, q0, dq0, u, q, dq)
      self.last_residual = r
      still = (np.abs(dq) < cfg.still_vel) & (np.abs(dq - dq0) < cfg.still_dvel)
      self.still_run = np.where(still, self.still_run + 1, 0)
      self.still_resid = np.where(still, self.still_resid + r, 0.0)
      self.g_free = np.maximum(0.0, self.g_free + r - cfg.drift)
      lock_score = np.where(self.still_run >= cfg.lock_steps, self.still_resid / cfg.lock_threshold, 0.0)
      lock_score = np.where(self.still_run >= cfg.lock_steps_long, np.maximum(lock_score, 1.0), lock_score)
      free_score = np.where(self.still_run == 0, self.g_free / self._free_thr, 0.0)
      cand = []
      for j in np.flatnonzero(~self.detected & ((lock_score >= 1.0) | (free_score >= 1.0))):
        kind, score = ("locked", lock_score[j]) if lock_score[j] >= 1.0 else ("free", free_score[j])
        cand.append((score, int(j), kind))
      if cand:
        score, j, kind = max(cand)
        new = Detection(joint=j, kind=kind, t_detect=float(t), joint_name=self.amap.joints[j],
                        score=float(score))
        self.detected[j] = True
        self.detections.append(new)
    self._prev = None if action is None else (q, dq, self.amap.target(action))
    return new


def detect_trajectory(traj: Dict[str, np.ndarray], meta: Dict[str, Any],
                      config: DetectorConfig = DetectorConfig(), t0: float = 0.0) -> List[Detection]:
  """Runs a Detector over ONE recorded trajectory: joint_pos, joint_vel [T+1, 12], action [T, 12]
  (action k applied between samples k and k+1; sample k at t0 + k * control_dt, or traj['t'])."""
  q = np.asarray(traj["joint_pos"])
  dq = np.asarray(traj["joint_vel"])
  a = np.asarray(traj["action"])
  if q.ndim != 2 or a.shape[0] != q.shape[0] - 1:
    raise ValueError(f"one trajectory expected: joint_pos [T+1, 12], action [T, 12]; got "
                     f"{q.shape} and {a.shape} (index the batch first)")
  det = Detector(meta, config)
  t = traj.get("t")
  t = t0 + np.arange(q.shape[0]) * det.amap.control_dt if t is None else np.asarray(t)
  for k in range(q.shape[0]):
    det.update(a[k] if k < a.shape[0] else None, q[k], dq[k], float(t[k]))
  return det.detections


def detect_batch(traj: Dict[str, np.ndarray], meta: Dict[str, Any],
                 config: DetectorConfig = DetectorConfig()) -> List[List[Detection]]:
  """detect_trajectory for every robot of a batched trajectory dict ([B, T+1, 12] ...)."""
  B = np.asarray(traj["joint_pos"]).shape[0]
  keys = ("joint_pos", "joint_vel", "action")
  return [detect_trajectory({k: np.asarray(traj[k])[b] for k in keys} | (
      {"t": traj["t"]} if "t" in traj else {}), meta, config) for b in range(B)]


def _cusum(x: np.ndarray) -> np.ndarray:
  """Running CUSUM max(0, g + x) along axis 0 of x [T, 12]; returns g [T, 12]."""
  g = np.zeros(x.shape[1:])
  out = np.empty_like(x)
  for k in range(x.shape[0]):
    g = np.maximum(0.0, g + x[k])
    out[k] = g
  return out


def calibrate(trajs: Sequence[Dict[str, np.ndarray]], meta: Dict[str, Any],
              config: DetectorConfig = DetectorConfig(), quantile: float = 99.0,
              margin: float = 1.2, skip: int = 4) -> DetectorConfig:
  """Per-joint residual scales and free-alarm thresholds from HEALTHY trajectories (system
  identification of the healthy residual, not a learned classifier): scale = the given quantile of
  |dq - dq_pred| and |q - q_pred| per joint; free_threshold = margin x the largest CUSUM seen.
  The first `skip` steps (the robot settling from its start pose) are left out."""
  amap = ActionMap(meta)
  rv, rq = [], []
  for tr in trajs:
    q, dq, a = (np.asarray(tr[k], np.float64) for k in ("joint_pos", "joint_vel", "action"))
    if q.shape[0] <= skip + 1:
      continue
    qp, vp = predict(amap, config, q[:-1], dq[:-1], amap.target(a))
    rv.append(np.abs(dq[1:] - vp)[skip:])
    rq.append(np.abs(q[1:] - qp)[skip:])
  pos = lambda x: tuple(float(v) for v in np.maximum(x, 1e-6))
  cfg = dataclasses.replace(config, scale=pos(np.percentile(np.concatenate(rv), quantile, axis=0)),
                            scale_pos=pos(np.percentile(np.concatenate(rq), quantile, axis=0)))
  w = cfg.pos_weight
  gmax = np.zeros(12)
  for v, p in zip(rv, rq):
    x = (v / np.asarray(cfg.scale) + w * p / np.asarray(cfg.scale_pos)) / (1 + w) - cfg.drift
    gmax = np.maximum(gmax, _cusum(x).max(axis=0))
  return dataclasses.replace(cfg, free_threshold=pos(margin * np.maximum(gmax, cfg.drift)))
