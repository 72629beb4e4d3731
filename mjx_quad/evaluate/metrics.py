"""Evaluation metrics (pure numpy, no jax): the trajectory dict, falls, COM paths, summaries.

Both rollout backends (`eval_mjx.rollout_mjx`, `eval_native.rollout_native`) return the same
trajectory dict, finished by `finish_trajectory`. Episodes never auto-reset: all `steps` control
steps run; a robot that falls keeps being simulated but every metric stops at its fall (the
`valid` mask).

Trajectory dict (numpy; B robots, T control steps, samples at t = 0, dt, ..., T*dt):
  qpos [B, T+1, nq], qvel [B, T+1, nv]
  com  [B, T+1, 3]   whole-robot centre of mass = `subtree_com[torso]`, recomputed from the
                     sampled qpos (mj_kinematics + mj_comPos; `mjx.kinematics` + `mjx.com_pos`),
                     so it belongs to the same instant as qpos (mj_step leaves subtree_com one
                     physics step behind)
  rpy  [B, T+1, 3]   torso roll, pitch, yaw (ZYX, rad)
  joint_pos, joint_vel [B, T+1, 12]   in robot.JOINT_NAMES order
  action [B, T, 12]  action applied during step k -> k+1
  fell [B, T+1]      fallen (or non-finite) at sample i; valid [B, T+1] alive up to and
                     including the first fall sample
  t [T+1]
"""
from __future__ import annotations

from typing import Any, Dict, Optional, Sequence

import numpy as np

COM_SOURCE = ("subtree_com[torso] (whole-robot centre of mass), recomputed from each sampled "
              "qpos with kinematics + comPos")
METRIC_KEYS = ("max_dx_mm", "max_dy_mm", "lateral_drift_mm", "distance_m", "mean_speed_mps",
               "fell", "time_to_fall_s")


def valid_mask(fell: np.ndarray) -> np.ndarray:
  """[..., T+1] fall flags -> alive mask: True up to and including the first fallen sample."""
  fell = np.asarray(fell, bool)
  before = np.cumsum(fell, axis=-1) - fell  # falls strictly before each sample
  return before == 0


def first_fall(fell: np.ndarray) -> Optional[int]:
  """Index of the first fallen sample of one trajectory [T+1], or None."""
  idx = np.flatnonzero(np.asarray(fell, bool))
  return int(idx[0]) if idx.size else None


def trajectory_metrics(com: np.ndarray, dt: float, fell: Optional[np.ndarray] = None) -> Dict[str, Any]:
  """Metrics of ONE COM path com [T+1, >=2] sampled every dt (sample 0 at t = 0).

  fell [T+1]: fallen at sample i (None = never). Everything after the first fall is ignored.
    distance_m        x(t_end) - x(0), t_end = the first fall sample or the last one
    mean_speed_mps    distance_m / t_end (0 if t_end = 0)
    lateral_drift_mm  max |y(t) - y(0)| over [0, t_end], mm
    fell, time_to_fall_s (None if no fall), duration_s (= t_end)
  """
  com = np.asarray(com, np.float64)
  n = com.shape[0]
  k = None if fell is None else first_fall(fell)
  end = n - 1 if k is None else k
  finite = np.all(np.isfinite(com[: end + 1, :2]), axis=-1)
  if not finite.all():  # non-finite physics (counted as a fall): stop at the last finite sample
    end = max(int(np.argmin(finite)) - 1, 0)
  x, y = com[: end + 1, 0], com[: end + 1, 1]
  t_end = end * dt
  dist = float(x[-1] - x[0])
  return {
      "distance_m": dist,
      "mean_speed_mps": dist / t_end if t_end > 0 else 0.0,
      "lateral_drift_mm": float(np.max(np.abs(y - y[0]))) * 1e3,
      "fell": k is not None,
      "time_to_fall_s": None if k is None else k * dt,
      "duration_s": t_end,
  }


def com_deviation(com_f: np.ndarray, com_h: np.ndarray, valid: Optional[np.ndarray] = None
                  ) -> Dict[str, float]:
  """Faulty vs healthy COM path (DESIGN "COM deviation"): max_t |x_f - x_h|, |y_f - y_h| in mm.

  com_f, com_h [T+1, >=2] on the same time grid; valid [T+1] restricts the max to samples
  where both robots are still up (e.g. valid_mask(fell_f) & valid_mask(fell_h)).
  """
  com_f = np.asarray(com_f, np.float64)
  com_h = np.asarray(com_h, np.float64)
  if com_f.shape != com_h.shape:
    raise ValueError(f"COM paths must have the same shape, got {com_f.shape} and {com_h.shape}")
  d = np.abs(com_f[:, :2] - com_h[:, :2])
  keep = np.all(np.isfinite(d), axis=-1)
  if valid is not None:
    keep &= np.asarray(valid, bool)
  d = d[keep]
  if d.shape[0] == 0:
    return {"max_dx_mm": 0.0, "max_dy_mm": 0.0}
  return {"max_dx_mm": float(d[:, 0].max()) * 1e3, "max_dy_mm": float(d[:, 1].max()) * 1e3}


def episode_metrics(traj: Dict[str, np.ndarray], i: int, ref: Optional[int], dt: float
                    ) -> Dict[str, Any]:
  """The METRIC_KEYS of robot i of a trajectory batch, COM deviation against robot `ref`."""
  m = trajectory_metrics(traj["com"][i], dt, traj["fell"][i])
  if ref is None or ref == i:
    m.update(max_dx_mm=0.0, max_dy_mm=0.0)
  else:
    both = traj["valid"][i] & traj["valid"][ref]
    m.update(com_deviation(traj["com"][i], traj["com"][ref], both))
  return m


def summarize(eps: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
  """Mean/max of per-episode metrics over episodes."""
  fell = np.array([e["fell"] for e in eps], bool)
  out = {"episodes": len(eps), "success_rate": float(1.0 - fell.mean()) if len(eps) else None}
  for k in ("distance_m", "mean_speed_mps", "lateral_drift_mm", "max_dx_mm", "max_dy_mm"):
    v = np.array([e[k] for e in eps], np.float64)
    out[f"mean_{k}" if not k.startswith("mean_") else k] = float(v.mean())
    out[f"max_{k}" if not k.startswith("max_") else k] = float(v.max())
  ttf = [e["time_to_fall_s"] for e in eps if e["time_to_fall_s"] is not None]
  out["mean_time_to_fall_s"] = float(np.mean(ttf)) if ttf else None
  return out


def quat_to_rpy_np(q: np.ndarray) -> np.ndarray:
  """(w, x, y, z) [..., 4] -> (roll, pitch, yaw) [..., 3], the env's ZYX formula, in numpy."""
  q = np.asarray(q, np.float64)
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
  pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
  yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
  return np.stack([roll, pitch, yaw], -1)


def finish_trajectory(traj: Dict[str, np.ndarray], dt: float) -> Dict[str, np.ndarray]:
  """A backend's raw samples -> the trajectory dict: numpy arrays, bool `fell`, + valid, rpy, t."""
  traj = {k: np.asarray(v) for k, v in traj.items()}
  traj["fell"] = traj["fell"].astype(bool)
  traj["valid"] = valid_mask(traj["fell"])
  traj["rpy"] = quat_to_rpy_np(traj["qpos"][..., 3:7])
  traj["t"] = np.arange(traj["qpos"].shape[1]) * dt
  return traj
