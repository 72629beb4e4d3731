"""Joint fault detector: which joint failed, how (free-swinging or locked) and when.

Numpy only (no jax): it runs on the robot computer beside `export.load_policy`. Streaming: call
`Detector.update(action, q, dq, t)` once per control step (25 ms) with the action the policy has
just chosen (in [-1, 1], mapped to the PD target as policy.json's `action` block says) and the
joint angles / velocities measured at time t. `detect_trajectory` runs it over a recorded
trajectory (evaluation.py's dict: joint_pos, joint_vel [T+1, 12], action [T, 12]).

Evidence (`detect_features`): per joint and step, the measured end angle/velocity against two
one-joint models integrated over the 5 physics substeps from the previous sample under the
previous step's target: healthy (motor torque tau = clip(kp (target - q) - kd dq, +-limit) on a
joint of effective inertia I_j with viscous damping b) and free (no motor torque), plus how still
the joint is and what it was commanded. A free joint's residual follows the missing PD torque, a
locked joint is still although the PD torque should move it; body loads and foot impacts misfit
the healthy model too but without that structure.

Decision (`detect_net`): an ensemble of small MLPs maps the last 200 ms of these features of a
joint and its two leg-mates to logits (healthy, free, locked), trained on native-MuJoCo rollouts of
policies/random_faults (benchmarks/train_detector.py; seeds 1, 4, 6, never the test seed 2). A
joint alarms when its log-odds logit[kind] - logit[healthy] exceeds the kind's threshold on
`persist` consecutive steps (thresholds: `calibrate` on 2.95 healthy robot-hours of seeds 3 and 5:
zero alarms there, plus a margin). Several joints above threshold in one step: the one of largest excess is blamed. A
detection is reported once per joint (latched); other joints stay monitored (several faults).
Numbers: docs/detector.md (benchmarks/detector.py).
"""
from __future__ import annotations

import dataclasses
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from mjx_quad.detect import features as F, net as detect_net
from mjx_quad.detect.features import predict  # noqa: F401  (the one-joint model the features use)

JOINT_NAMES = ("FR_abd", "FR_hip", "FR_knee", "FL_abd", "FL_hip", "FL_knee",
               "RR_abd", "RR_hip", "RR_knee", "RL_abd", "RL_hip", "RL_knee")
KINDS = ("free", "locked")

# our robot (models/quadruped.xml): diagonal of the joint-space inertia at the home pose with the
# torso fixed (mj_fullM, armature 0.01 included) and the joint damping
_INERTIA = (0.0308, 0.0263, 0.0130) * 4
_DAMPING = 0.3
# scales of the classifier's residual features (frozen with its weights, detector_weights.npz):
# 99th percentile of healthy |dq - dq_pred| (rad/s) and |q - q_pred| (rad) per joint on 0.12
# robot-hours of seed 1 (benchmarks/detector.py); only normalisers, the classifier is trained on them
_SCALE = (5.167, 7.815, 13.35, 5.876, 8.825, 17.72, 4.904, 8.512, 2.782, 4.358, 8.052, 11.44)
_SCALE_POS = (0.09568, 0.1585, 0.2785, 0.09378, 0.1594, 0.3797, 0.1086, 0.1628, 0.05948, 0.1019,
              0.1655, 0.2633)


@dataclasses.dataclass(frozen=True)
class DetectorConfig:
  inertia: Sequence[float] = _INERTIA     # I_j, kg m^2
  damping: Sequence[float] = (_DAMPING,) * 12
  scale: Sequence[float] = _SCALE         # velocity residual scale per joint, rad/s
  scale_pos: Sequence[float] = _SCALE_POS  # angle residual scale per joint, rad
  weights: str = ""                       # classifier weights file ("" = detect_net.WEIGHTS)
  threshold: Optional[Tuple[float, float]] = None  # log-odds alarm levels (free, locked); None =
                                          # the weights file's (calibrated, see `calibrate`)
  persist: int = 2                        # the log-odds must exceed it on this many steps in a row
  warmup_steps: int = 4                   # steps after the first sample with no alarms (the
                                          # robot settles from its start pose)


@dataclasses.dataclass(frozen=True)
class Detection:
  joint: int            # 0..11, JOINT_NAMES order (policy.json's action.joints)
  kind: str             # "free" | "locked"
  t_detect: float       # time (s) of the sample at which the alarm fired
  joint_name: str = ""
  score: float = 0.0    # the statistic at the alarm (log-odds) minus its threshold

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
    self.kp, self.kd = float(act["kp"]), float(act["kd"])
    self.limit = np.asarray(act["torque_limit"], np.float64)  # one number, or one per joint
    self.control_dt = float(meta.get("control_dt", 0.025))
    self.physics_dt = float(meta.get("physics_dt", 0.005))
    self.substeps = max(1, int(round(self.control_dt / self.physics_dt)))

  def target(self, action: np.ndarray) -> np.ndarray:
    a = np.clip(np.nan_to_num(np.asarray(action, np.float64)), -1.0, 1.0)
    return self.home + a * self.target_range


POLICY_WEIGHTS = "detector_weights.npz"  # a policy's own detector, next to its policy.json


def weights_for(policy_dir: str) -> str:
  """The weights file for a policy: POLICY_DIR/detector_weights.npz when the policy ships its own
  (trained on its gait: the classifier does not transfer between gaits, docs/detector.md), else
  the package's (trained on policies/random_faults)."""
  own = os.path.join(policy_dir, POLICY_WEIGHTS)
  return own if os.path.isfile(own) else detect_net.WEIGHTS


def _weights(config: DetectorConfig) -> Dict[str, np.ndarray]:
  """The classifier weights of `config` (the shipped file unless config.weights names another)."""
  return detect_net.load(config.weights or detect_net.WEIGHTS)


class Detector:
  """Streaming detector; `update` once per control step, in time order."""

  def __init__(self, meta: Dict[str, Any], config: DetectorConfig = DetectorConfig()):
    self.amap = ActionMap(meta)
    self.config = config
    n = len(self.amap.joints)
    if n != 12 or any(len(x) != n for x in (config.inertia, config.damping, config.scale, config.scale_pos)):
      raise ValueError("the detector config needs 12 values per joint parameter")
    self.params = _weights(config)
    self.threshold = np.asarray(self.params["threshold"] if config.threshold is None else config.threshold,
                                np.float64)
    self.reset()

  def reset(self) -> None:
    n = len(self.amap.joints)
    self._prev = None  # (q, dq, target) of the previous sample
    self.steps = 0     # samples seen
    self.hist = np.zeros((F.WINDOW, n, len(F.BASE)), np.float32)  # step features, oldest first
    self.odds = np.full((max(1, self.config.persist), n, 2), -np.inf)  # log-odds, last steps
    self.detected = np.zeros(n, bool)
    self.detections: List[Detection] = []

  def update(self, action: Optional[np.ndarray], q: np.ndarray, dq: np.ndarray, t: float
             ) -> Optional[Detection]:
    """Feeds the sample at time t: joint angles q [12], velocities dq [12] (rad, rad/s) and the
    action chosen at t (applied until the next sample; None at the end of a record). Returns the
    new Detection when a joint's alarm fires at this sample (the strongest, if several), else None."""
    q = np.asarray(q, np.float64)
    dq = np.asarray(dq, np.float64)
    new = None
    self.steps += 1
    if self._prev is not None:
      q0, dq0, u = self._prev
      self.hist = np.roll(self.hist, -1, axis=0)
      self.hist[-1] = F.step_features(self.amap, self.config, q0, dq0, u, q, dq)
      if self.steps > self.config.warmup_steps + 1:
        self.odds = np.roll(self.odds, -1, axis=0)
        self.odds[-1] = detect_net.log_odds(self.params, F.window_features(self.hist))
        new = self._alarm(self.odds.min(axis=0), t)
    self._prev = None if action is None else (q, dq, self.amap.target(action))
    return new

  def _alarm(self, stat: np.ndarray, t: float) -> Optional[Detection]:
    """stat [12, 2]: log-odds of the last `persist` steps, their minimum. Fires for the joint and
    kind of largest excess over the threshold among the undetected joints above it."""
    excess = np.where(self.detected[:, None], -np.inf, stat - self.threshold)
    j, k = np.unravel_index(int(np.argmax(excess)), excess.shape)
    if not excess[j, k] >= 0.0:
      return None
    new = Detection(joint=int(j), kind=KINDS[k], t_detect=float(t), joint_name=self.amap.joints[j],
                    score=float(stat[j, k] - self.threshold[k]))
    self.detected[j] = True
    self.detections.append(new)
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


def log_odds_trajectory(traj: Dict[str, np.ndarray], meta: Dict[str, Any],
                        config: DetectorConfig = DetectorConfig()) -> np.ndarray:
  """Log-odds [T, 12, 2] (free, locked) of every step of ONE trajectory, vectorised (what the
  streaming Detector computes at samples 1..T; the warmup steps are not masked)."""
  amap = ActionMap(meta)
  q, dq, a = (np.asarray(traj[k], np.float64) for k in ("joint_pos", "joint_vel", "action"))
  st = F.step_features(amap, config, q[:-1], dq[:-1], amap.target(a), q[1:], dq[1:])
  return detect_net.log_odds(_weights(config), F.trajectory_windows(st.astype(np.float32)))


def calibrate(trajs: Sequence[Dict[str, np.ndarray]], meta: Dict[str, Any],
              config: DetectorConfig = DetectorConfig(), margin: float = 0.5) -> DetectorConfig:
  """Alarm thresholds from HEALTHY trajectories: per kind, the largest statistic the detector
  thresholds (the minimum log-odds over `persist` consecutive steps, after the warmup) + margin,
  so these trajectories give no alarm."""
  p = max(1, config.persist)
  top = np.full(2, -np.inf)
  for tr in trajs:
    s = log_odds_trajectory(tr, meta, config)[config.warmup_steps:]  # row t: sample t + 1
    if s.shape[0] >= p:
      stat = np.min(np.stack([s[i:s.shape[0] - p + 1 + i] for i in range(p)]), axis=0)
      top = np.maximum(top, stat.max(axis=(0, 1)))
  return dataclasses.replace(config, threshold=tuple(float(x + margin) for x in top))
