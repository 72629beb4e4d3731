"""The fault detector (mjx_quad.detect.detector) on synthetic joint signals and on short native-MuJoCo
rollouts of the shipped policy (CPU, ~15 s).

Synthetic: twelve independent joints follow the detector's own one-joint PD model at the physics
step (5 ms) under a trot-like sine command plus a smooth load torque; from the onset one joint
loses its motor (free: it then moves under the load alone) or is held (locked). The classifier is
trained on the policy's gait, not on this one: the synthetic faults must be flagged on the right
joint, but a synthetic healthy signal is out of its training distribution, so "no alarm when
healthy" is tested on rollouts of the policy (benchmarks/detector.py measures the rates,
docs/detector.md).
"""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

from mjx_quad.detect import detector as detect

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
with open(os.path.join(ROOT, "policies", "random_faults", "policy.json")) as f:
  META = json.load(f)
STEPS, ONSET = 120, 1.0


def synthetic(joint=None, kind=None, onset=ONSET, seed=0):
  amap = detect.ActionMap(META)
  cfg = detect.DetectorConfig()
  rng = np.random.default_rng(seed)
  inertia, damping = np.asarray(cfg.inertia), np.asarray(cfg.damping)
  t = np.arange(STEPS) * amap.control_dt
  ph = rng.uniform(0, 2 * np.pi, 12)
  a = 0.4 * np.sin(2 * np.pi * 2.0 * t[:, None] + ph)
  load_ph = rng.uniform(0, 2 * np.pi, 12)
  q = amap.home.copy()
  v = np.zeros(12)
  qs, vs = [q.copy()], [v.copy()]
  h = amap.physics_dt
  for k in range(STEPS):
    u = amap.target(a[k])
    for s in range(amap.substeps):
      tt = k * amap.control_dt + s * h
      tau = np.clip(amap.kp * (u - q) - amap.kd * v, -amap.limit, amap.limit)
      load = 3.0 * np.sin(2 * np.pi * 2.0 * tt + load_ph)
      if joint is not None and tt >= onset:
        tau[joint] = 0.0
        if kind == "free":
          load[joint] = -4.0 * np.sin(q[joint] - amap.home[joint] + 1.0)  # gravity-like
      v = v + h * (tau + load - damping * v) / inertia
      if joint is not None and kind == "locked" and tt >= onset:
        v[joint] = 0.0
      q = q + h * v
    qs.append(q.copy())
    vs.append(v.copy())
  return {"joint_pos": np.asarray(qs), "joint_vel": np.asarray(vs), "action": a}


def test_free_swing_flagged_on_the_right_joint():
  for j in (2, 7):
    dets = detect.detect_trajectory(synthetic(j, "free"), META)
    assert dets and (dets[0].joint, dets[0].kind) == (j, "free"), dets
    assert ONSET < dets[0].t_detect <= ONSET + 0.2 + 1e-9, dets[0]


def test_lock_flagged_on_the_right_joint():
  for j in (0, 10):
    dets = detect.detect_trajectory(synthetic(j, "locked"), META)
    assert dets and (dets[0].joint, dets[0].kind) == (j, "locked"), dets
    assert ONSET < dets[0].t_detect <= ONSET + 0.2 + 1e-9, dets[0]


def test_streaming_equals_batch_and_latches():
  traj = synthetic(2, "free")
  det = detect.Detector(META)
  out = [det.update(traj["action"][k] if k < STEPS else None, traj["joint_pos"][k],
                    traj["joint_vel"][k], k * 0.025) for k in range(STEPS + 1)]
  fired = [d for d in out if d is not None]
  assert fired == detect.detect_trajectory(traj, META)
  assert len({d.joint for d in fired}) == len(fired)  # one report per joint


def test_streaming_log_odds_equal_the_vectorised_ones():
  """The streaming Detector (ring buffer, one step at a time) computes the same classifier
  log-odds as the vectorised path that training and `calibrate` use (stacked windows)."""
  traj = synthetic(7, "free", seed=1)
  ref = detect.log_odds_trajectory(traj, META)
  det = detect.Detector(META, detect.DetectorConfig(persist=1))
  for k in range(STEPS + 1):
    det.update(traj["action"][k] if k < STEPS else None, traj["joint_pos"][k], traj["joint_vel"][k], k * 0.025)
    if k > det.config.warmup_steps:
      np.testing.assert_allclose(det.odds[-1], ref[k - 1], rtol=1e-4, atol=1e-4)


# ============================================================================ native rollouts
FAULTS = (("FR_hip", "free", 1.2), ("RR_knee", "locked", 1.5), ("FL_knee", "free", 2.0),
          ("RL_abd", "locked", 0.8))


@pytest.fixture(scope="module")
def rollouts():
  """4 fault episodes (3 s) and 4 healthy ones (5 s) of policies/random_faults, native MuJoCo,
  seed 7 (neither a training/calibration seed 1, 3, 4 nor the benchmark's test seed 2)."""
  from mjx_quad.detect import measure as detect_eval
  from mjx_quad import evaluate as ev
  from mjx_quad.sim import robot
  conds = [{"spec": f"{n}:{k}@{t:g}", "joint": robot.JOINT_NAMES.index(n), "kind": k, "onset": t}
           for n, k, t in FAULTS]
  return detect_eval.generate(ev.load(os.path.join(ROOT, "policies", "random_faults")), conds, 4,
                              seed=7, fault_s=3.0, healthy_s=5.0)


def _episode(data, group, b, end=None):
  return {k: data[f"{group}_{k}"][b][:None if end is None else end + (k != "action")]
          for k in ("joint_pos", "joint_vel", "action")}


def test_policy_rollouts_faults_flagged_healthy_quiet(rollouts):
  """Each injected fault is the first detection, with its joint and kind, within 200 ms of its
  onset; the healthy episodes (while up) give no alarm."""
  for b, (name, kind, onset) in enumerate(FAULTS):
    dets = detect.detect_trajectory(_episode(rollouts, "fault", b), META)
    assert dets and (dets[0].joint_name, dets[0].kind) == (name, kind), (name, kind, dets)
    assert onset < dets[0].t_detect <= onset + 0.2 + 1e-9, dets[0]
  for b in range(4):
    fell = np.flatnonzero(rollouts["healthy_fell"][b])
    up = fell[0] if fell.size else None
    assert detect.detect_trajectory(_episode(rollouts, "healthy", b, up), META) == [], b


def test_calibrate_sets_the_level_of_no_alarm(rollouts):
  """calibrate's threshold is the largest statistic the detector thresholds (+ margin): with a
  small positive margin the calibration trajectories give no alarm, with a small negative one the
  trajectory that reached the maximum alarms."""
  trajs = [_episode(rollouts, "healthy", b) for b in range(4)]
  cfg = detect.calibrate(trajs, META, margin=1e-3)
  assert len(cfg.threshold) == 2 and all(np.isfinite(cfg.threshold))
  assert all(detect.detect_trajectory(tr, META, cfg) == [] for tr in trajs)
  low = dataclasses.replace(cfg, threshold=tuple(x - 2e-3 for x in cfg.threshold))
  assert any(detect.detect_trajectory(tr, META, low) for tr in trajs)
