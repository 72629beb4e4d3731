"""Per-step, per-joint evidence features of the fault detector (numpy only).

For the step from sample k-1 to sample k (the PD target u_{k-1} of the action chosen at k-1 held
over the step), `step_features` compares what the joint did with two one-joint models integrated
from sample k-1 (`detect.predict`): the healthy one (PD torque) and the free one (no motor
torque). Per joint, in this order (`BASE`):

  r_v, r_q    measured - healthy prediction of the end velocity / angle (over the joint's scale)
  d_v, d_q    healthy - free prediction: what the PD torque alone should have done
  v           measured velocity (/ 5 rad/s)
  still_q     log10 |q_k - q_{k-1}| (a locked joint barely moves: ~1e-4 rad per step)
  still_v     log10 |dq_k|
  err         target - angle at sample k-1 (/ 0.5 rad): the command the joint should follow
  tau         PD torque at sample k-1 over the torque limit

A free joint's residual follows -d (the missing PD torque), a locked one is still although d is
large; body loads and foot impacts move r without that structure. `window_features` stacks the
last `WINDOW` steps of a joint's features with a few of its two leg-mates' (so a neighbour's fault,
which also disturbs this joint, is told apart) and the joint's one-hot: the input of the
classifier (`detect_net`). The same functions serve the streaming detector (one step at a time,
a ring buffer) and the vectorised training/evaluation code ([..., T, 12, F] arrays).
"""
from __future__ import annotations

import numpy as np

BASE = ("r_v", "r_q", "d_v", "d_q", "v", "still_q", "still_v", "err", "tau")
MATE = (0, 1, 2, 5)          # the leg-mates' features that are stacked too (r_v, r_q, d_v, still_q)
WINDOW = 8                   # steps of history (200 ms)
NJ = 12
# joint -> its two leg-mates (same leg, next joints in abd/hip/knee order, cyclic)
MATES = np.array([[3 * (j // 3) + (j + 1) % 3, 3 * (j // 3) + (j + 2) % 3] for j in range(NJ)])
N_INPUT = WINDOW * (len(BASE) + 2 * len(MATE)) + NJ


def predict(amap, cfg, q: np.ndarray, dq: np.ndarray,
            target: np.ndarray, gain: float = 1.0):
  """End-of-step (angle, velocity) of the healthy one-joint model (substeps of semi-implicit Euler,
  as the simulator integrates), from (q, dq) under a fixed PD target. Works on [..., 12] arrays.
  gain scales the motor torque (0: the free-joint hypothesis)."""
  inertia = np.asarray(cfg.inertia, np.float64)
  damping = np.asarray(cfg.damping, np.float64)
  h = amap.physics_dt
  q = np.array(q, np.float64)
  v = np.array(dq, np.float64)
  for _ in range(amap.substeps):
    tau = gain * np.clip(amap.kp * (target - q) - amap.kd * v, -amap.limit, amap.limit)
    v = v + h * (tau - damping * v) / inertia
    q = q + h * v
  return q, v


def step_features(amap, cfg, q0, dq0, target, q, dq) -> np.ndarray:
  """Features [..., 12, len(BASE)] of one step (or of [..., 12] arrays of many steps)."""
  q0, dq0, q, dq = (np.asarray(x, np.float64) for x in (q0, dq0, q, dq))
  target = np.asarray(target, np.float64)
  qh, vh = predict(amap, cfg, q0, dq0, target)
  qf, vf = predict(amap, cfg, q0, dq0, target, gain=0.0)
  sv, sq = np.asarray(cfg.scale, np.float64), np.asarray(cfg.scale_pos, np.float64)
  tau = np.clip(amap.kp * (target - q0) - amap.kd * dq0, -amap.limit, amap.limit) / amap.limit
  f = np.stack([(dq - vh) / sv, (q - qh) / sq, (vh - vf) / sv, (qh - qf) / sq, dq / 5.0,
                np.log10(np.abs(q - q0) + 1e-5), np.log10(np.abs(dq) + 1e-3),
                (target - q0) / 0.5, tau], axis=-1)
  return np.nan_to_num(np.clip(f, -50.0, 50.0))


def window_features(hist: np.ndarray) -> np.ndarray:
  """Classifier inputs [..., 12, N_INPUT] from the last WINDOW steps of step features
  hist [..., WINDOW, 12, F] (oldest first; zeros before the first step)."""
  own = np.moveaxis(hist, -3, -2)                                 # [..., 12, W, F]
  mates = own[..., MATES, :, :][..., list(MATE)]                  # [..., 12, 2, W, M]
  lead = own.shape[:-3]
  onehot = np.broadcast_to(np.eye(NJ, dtype=own.dtype), lead + (NJ, NJ))
  return np.concatenate([own.reshape(lead + (NJ, -1)), mates.reshape(lead + (NJ, -1)), onehot], -1)


def trajectory_windows(step: np.ndarray) -> np.ndarray:
  """Window features [T, 12, N_INPUT] of every step of one record's step features [T, 12, F]
  (step t's window holds steps t-WINDOW+1..t, zero-padded), as the streaming detector sees them."""
  T = step.shape[0]
  pad = np.concatenate([np.zeros((WINDOW - 1,) + step.shape[1:], step.dtype), step])
  hist = np.stack([pad[w:w + T] for w in range(WINDOW)], axis=1)  # [T, W, 12, F]
  return window_features(hist)
