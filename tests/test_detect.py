"""The fault detector (mjx_quad.detect) on synthetic joint signals (numpy, CPU, < 1 s).

Twelve independent joints follow the detector's own one-joint PD model at the physics step
(5 ms) under a trot-like sine command plus a smooth load torque; from the onset one joint loses
its motor (free: it then moves under the load alone) or is held (locked). Native-MuJoCo rollouts
of the shipped policy are measured by benchmarks/detector.py (docs/detector.md), not here: their
thresholds are calibrated per gait and a scripted open-loop gait is not that gait.
"""
from __future__ import annotations

import json
import os

import numpy as np

from mjx_quad import detect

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


def test_healthy_no_alarm():
  for seed in range(3):
    assert detect.detect_trajectory(synthetic(seed=seed), META) == []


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
