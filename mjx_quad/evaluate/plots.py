"""PNG plots (matplotlib, Agg) of an evaluation; the rollout video is video.py."""
from __future__ import annotations

import os
from typing import Dict, List, Optional, Sequence

import numpy as np

from mjx_quad.sim import robot


def _plt():
  import matplotlib
  matplotlib.use("Agg", force=True)
  import matplotlib.pyplot as plt
  return plt


def _mark_onset(ax, onset: Optional[float]):
  if onset is not None and onset > 0:
    ax.axvline(onset, color="r", ls=":", lw=1.2, label=f"fault onset {onset:g} s")


def _upto(valid: np.ndarray) -> int:
  """Number of samples to draw: up to and including the first fall."""
  return int(np.sum(valid))


def _save(plt, fig, path: str, dpi: int = 110) -> str:
  """Saves `fig` to `path` (tight layout) and closes it."""
  fig.tight_layout()
  fig.savefig(path, dpi=dpi)
  plt.close(fig)
  return path


def _finish(plt, fig, ax, path: str, xlabel: str, ylabel: str, title: str) -> str:
  """Labels, grid and legend of a one-axes figure; saves it to `path` and closes it."""
  ax.set_xlabel(xlabel)
  ax.set_ylabel(ylabel)
  ax.set_title(title)
  ax.grid(alpha=0.3)
  ax.legend(fontsize=8)
  return _save(plt, fig, path)


def com_xy(path: str, traj: Dict[str, np.ndarray], i_f: int, i_h: int, title: str,
           onset: Optional[float] = None) -> str:
  """COM path in the horizontal plane, faulty robot i_f against healthy robot i_h."""
  plt = _plt()
  fig, ax = plt.subplots(figsize=(8, 4.5))
  t = traj["t"]
  for i, name, style in ((i_h, "healthy", "k--"), (i_f, "faulty", "C0-")):
    n = _upto(traj["valid"][i])
    c = traj["com"][i, :n]
    ax.plot(c[:, 0], c[:, 1] * 1e3, style, lw=1.5, label=name)
    if traj["fell"][i].any():
      ax.plot(c[-1, 0], c[-1, 1] * 1e3, "x", color="k" if style.startswith("k") else style[:2], ms=10,
              label=f"{name} fell at {t[n - 1]:.2f} s")
  if onset is not None and onset > 0:
    k = int(round(onset / (t[1] - t[0])))
    if k < traj["com"].shape[1] and traj["valid"][i_f, k]:
      ax.plot(traj["com"][i_f, k, 0], traj["com"][i_f, k, 1] * 1e3, "ro", label=f"onset {onset:g} s")
  ax.plot(traj["com"][i_f, 0, 0], traj["com"][i_f, 0, 1] * 1e3, "ks", ms=5, label="start")
  return _finish(plt, fig, ax, path, "COM x (m)", "COM y (mm)", title)


def com_deviation(path: str, traj: Dict[str, np.ndarray], i_f: int, i_h: int, title: str,
                  onset: Optional[float] = None, targets_mm: Optional[Dict[str, float]] = None) -> str:
  """dx(t), dy(t) = faulty - healthy COM (mm), with the seed's bounds."""
  plt = _plt()
  fig, ax = plt.subplots(figsize=(8, 3.8))
  n = int(np.sum(traj["valid"][i_f] & traj["valid"][i_h]))
  t = traj["t"][:n]
  d = (traj["com"][i_f, :n, :2] - traj["com"][i_h, :n, :2]) * 1e3
  ax.plot(t, d[:, 0], label="dx = x_f - x_h")
  ax.plot(t, d[:, 1], label="dy = y_f - y_h")
  if targets_mm:
    for k, c in (("max_dx_mm", "C0"), ("max_dy_mm", "C1")):
      if k in targets_mm:
        for s in (1, -1):
          ax.axhline(s * targets_mm[k], color=c, ls=":", lw=0.8,
                     label=f"seed bound |{k[4:6]}| <= {targets_mm[k]:g} mm" if s > 0 else None)
  _mark_onset(ax, onset)
  return _finish(plt, fig, ax, path, "time (s)", "COM deviation (mm)", title)


def attitude(path: str, traj: Dict[str, np.ndarray], i_f: int, i_h: int, title: str,
             onset: Optional[float] = None) -> str:
  """Roll, pitch and heading (yaw, unwrapped) over time, faulty vs healthy."""
  plt = _plt()
  fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
  for i, name, style in ((i_h, "healthy", "k--"), (i_f, "faulty", "C0-")):
    n = _upto(traj["valid"][i])
    rpy = np.rad2deg(traj["rpy"][i, :n].copy())
    rpy[:, 2] = np.rad2deg(np.unwrap(traj["rpy"][i, :n, 2]))
    for ax, k in zip(axes, range(3)):
      ax.plot(traj["t"][:n], rpy[:, k], style, lw=1.2, label=name)
  for ax, lab in zip(axes, ("roll (deg)", "pitch (deg)", "heading (deg)")):
    ax.set_ylabel(lab)
    ax.grid(alpha=0.3)
    _mark_onset(ax, onset)
  axes[0].legend(fontsize=8)
  axes[0].set_title(title)
  axes[-1].set_xlabel("time (s)")
  return _save(plt, fig, path)


def joint_velocities(path: str, traj: Dict[str, np.ndarray], i: int, title: str,
                     failed: Sequence[int] = (), onset: Optional[float] = None) -> str:
  """Angular velocity of all 12 joints of robot i (rows legs, columns abd/hip/knee), failed ones red."""
  plt = _plt()
  fig, axes = plt.subplots(4, 3, figsize=(11, 8.5), sharex=True)
  n = _upto(traj["valid"][i])
  t = traj["t"][:n]
  for j, name in enumerate(robot.JOINT_NAMES):
    ax = axes[j // 3, j % 3]
    bad = j in failed
    ax.plot(t, traj["joint_vel"][i, :n, j], color="r" if bad else "C0", lw=0.9)
    ax.set_title(name + ("  (FAILED)" if bad else ""), fontsize=9, color="r" if bad else "k",
                 fontweight="bold" if bad else "normal")
    if bad:
      for s in ax.spines.values():
        s.set_edgecolor("r")
        s.set_linewidth(1.5)
    _mark_onset(ax, onset)
    ax.grid(alpha=0.3)
    if j % 3 == 0:
      ax.set_ylabel("rad/s")
  for ax in axes[-1]:
    ax.set_xlabel("time (s)")
  fig.suptitle(title)
  return _save(plt, fig, path, dpi=100)


def matrix_heatmap(path: str, metrics: Dict) -> str:
  """Rows joints, columns free/locked; colour success rate, annotated with success and v/v_h."""
  plt = _plt()
  joints = list(metrics["matrix"])
  kinds = ("free", "locked")
  succ = np.array([[metrics["matrix"][j][k]["success_rate"] for k in kinds] for j in joints])
  fig, ax = plt.subplots(figsize=(5.2, 8))
  im = ax.imshow(succ, vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
  for r, j in enumerate(joints):
    for c, k in enumerate(kinds):
      cell = metrics["matrix"][j][k]
      v = cell["speed_rel_healthy"]
      txt = f"{cell['success_rate']:.0%}" + ("" if v is None else f"\nv {v:.2f}x")
      ax.text(c, r, txt, ha="center", va="center", fontsize=8,
              color="k" if 0.25 < cell["success_rate"] < 0.85 else "w" if cell["success_rate"] <= 0.25 else "k")
  ax.set_xticks(range(len(kinds)), kinds)
  ax.set_yticks(range(len(joints)), joints)
  h = metrics["healthy"]
  ax.set_title(f"success rate, {metrics['episodes']} starts x {metrics['duration_s']:g} s\n"
               f"healthy: {h['success_rate']:.0%}, v {h['mean_speed_mps']:.3f} m/s", fontsize=9)
  fig.colorbar(im, ax=ax, fraction=0.05, label="success rate (no fall)")
  return _save(plt, fig, path)


def double_heatmap(path: str, metrics: Dict) -> str:
  """The double-fault matrix of an eval.py double.json. Left: every pair once, a row per (joint,
  kind) of the later leg (FL, RR, RL) and a column per (joint, kind) of the earlier one (FR, FL, RR),
  JOINT_NAMES order, the legs' blocks outlined, cells of a leg with itself empty; colour the pair's
  success rate. Right: the 12 pair classes (legs x kinds), annotated with the class's success and
  its worst pair's."""
  from mjx_quad.evaluate.pairs import _RELATION as _RELATION_OF, KIND_PAIRS, RELATIONS
  from mjx_quad.sim.faults import KINDS
  plt = _plt()
  conds = [(j, k) for j in robot.JOINT_NAMES for k in KINDS]
  per_leg = len(conds) // len(robot.LEGS)
  rows, cols = conds[per_leg:], conds[:-per_leg]
  grid = np.full((len(rows), len(cols)), np.nan)
  for c, (ja, ka) in enumerate(cols):
    for r, (jb, kb) in enumerate(rows):
      cell = metrics["pairs"].get(f"{ja}:{ka},{jb}:{kb}")  # keyed by the lower joint index first
      if cell is not None:
        grid[r, c] = cell["success_rate"]
  fig, (ax, axc) = plt.subplots(1, 2, figsize=(12, 5.8), gridspec_kw={"width_ratios": [1.25, 1]})
  im = ax.imshow(grid, vmin=0.0, vmax=1.0, cmap="RdYlGn", interpolation="nearest")
  ax.set_xticks(range(len(cols)), [f"{j} {k[0]}" for j, k in cols], rotation=90, fontsize=6)
  ax.set_yticks(range(len(rows)), [f"{j} {k[0]}" for j, k in rows], fontsize=6)
  for x in range(per_leg, len(cols), per_leg):
    ax.axvline(x - 0.5, color="k", lw=0.8)
    ax.axhline(x - 0.5, color="k", lw=0.8)
  legs = robot.LEGS
  blocks = "\n".join(f"{legs[b]} x {legs[a]}: {_RELATION_OF[frozenset((legs[a], legs[b]))]}"
                     for b in range(1, len(legs)) for a in range(b))
  ax.text(len(cols) - 0.7, -0.3, "blocks (row leg x column leg):\n" + blocks, ha="right", va="top", fontsize=7)
  ax.set_title(f"{metrics['success_rate']:.0%} of {len(metrics['pairs'])} pairs x {metrics['episodes']} starts "
               f"survive {metrics['duration_s']:g} s ({metrics['backend']})\nf free, l locked", fontsize=9)
  cls = np.array([[metrics["classes"][f"{r}:{k}"]["success_rate"] for k in KIND_PAIRS] for r in RELATIONS])
  axc.imshow(cls, vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
  for r, rel in enumerate(RELATIONS):
    for c, k in enumerate(KIND_PAIRS):
      cell = metrics["classes"][f"{rel}:{k}"]
      axc.text(c, r, f"{cell['success_rate']:.0%}\nworst {cell['worst_success_rate']:.0%}", ha="center",
               va="center", fontsize=9, color="w" if cell["success_rate"] <= 0.25 else "k")
  axc.set_xticks(range(len(KIND_PAIRS)), KIND_PAIRS, fontsize=8)
  axc.set_yticks(range(len(RELATIONS)), RELATIONS, fontsize=8)
  h = metrics["healthy"]
  onset = metrics.get("onset_s")
  onset = f"{onset[0]:g}..{onset[1]:g}" if isinstance(onset, (list, tuple)) else f"{onset:g}"
  axc.set_title(f"per pair class (onsets {onset} s)\nhealthy {h['success_rate']:.0%}, "
                f"v {h['mean_speed_mps']:.3f} m/s", fontsize=9)
  fig.colorbar(im, ax=axc, fraction=0.05, label="success rate (no fall)")
  return _save(plt, fig, path, dpi=90)


def robustness_heatmap(path: str, metrics: Dict) -> str:
  """Rows variants, columns fault cases (robustness.json); colour the no-fall rate, each row
  labelled with its overall rate and the healthy case's speed."""
  plt = _plt()
  names, cases = list(metrics["variants"]), metrics["cases"]
  V = metrics["variants"]
  rate = np.array([[V[n]["cases"][c]["no_fall"] for c in cases] for n in names]).reshape(len(names), len(cases))
  fig, ax = plt.subplots(figsize=(max(8.0, 0.26 * len(cases) + 4), 0.42 * len(names) + 2.6))
  im = ax.imshow(rate, vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto", interpolation="nearest")
  ax.set_xticks(range(len(cases)), ["healthy" if c == "none" else c for c in cases], rotation=90, fontsize=6)
  ax.set_yticks(range(len(names)), [f"{n}  {V[n]['overall_no_fall']:.0%}, v {V[n]['healthy_speed_mps']:.2f}"
                                    for n in names], fontsize=7)
  for x in (0.5, 24.5):  # healthy | onset 0 | mid-gait onset
    if x < len(cases):
      ax.axvline(x, color="k", lw=0.8)
  lo, hi = metrics["mid_onset_s"]
  ax.set_title(f"no-fall rate, {metrics['episodes']} starts per cell, {metrics['duration_s']:g} s, "
               f"{metrics['backend']}; faults from 0 s | from {lo:g}..{hi:g} s", fontsize=9)
  fig.colorbar(im, ax=ax, fraction=0.03, label="no-fall rate")
  return _save(plt, fig, path)


def command_tracking(path: str, traj: Dict[str, np.ndarray], rows: Sequence[int], labels: Sequence[str],
                     schedule, onsets: Sequence[Optional[float]]) -> str:
  """Commanded vs measured heading-frame vx, vy and yaw rate over time, and the top-down path, of
  the robots `rows` of traj (e.g. healthy and one fault case; eval.py --commands)."""
  from mjx_quad.evaluate import command_eval
  plt = _plt()
  fig, axes = plt.subplots(1, 4, figsize=(17, 3.6))
  t = traj["t"]
  cmd = command_eval.commanded(schedule, t)
  meas = command_eval.measured(traj)
  for a, (ax, lab) in enumerate(zip(axes[:3], ("vx (m/s)", "vy (m/s)", "yaw rate (rad/s)"))):
    ax.plot(t, cmd[:, a], "k--", lw=1.2, label="command")
    for r, name, on in zip(rows, labels, onsets):
      n = _upto(traj["valid"][r])
      ax.plot(t[:n], meas[r, :n, a], lw=1, label=name)
      _mark_onset(ax, on)
    ax.set_xlabel("time (s)"); ax.set_ylabel(lab); ax.grid(alpha=0.3)
  axes[0].legend(fontsize=7)
  for r, name in zip(rows, labels):
    n = _upto(traj["valid"][r])
    axes[3].plot(traj["qpos"][r, :n, 0], traj["qpos"][r, :n, 1], lw=1, label=name)
  axes[3].set_xlabel("x (m)"); axes[3].set_ylabel("y (m)"); axes[3].set_aspect("equal", "datalim")
  axes[3].grid(alpha=0.3); axes[3].set_title("path (top down)")
  fig.suptitle("command schedule: commanded vs measured")
  return _save(plt, fig, path)


def scenario_plots(out_dir: str, result: Dict, name: str) -> List[str]:
  """All PNGs of a scenario run (faulty episode 0 vs healthy episode 0)."""
  traj, m = result["traj"], result["metrics"]
  E = m["episodes"]
  onset = result["onset"]
  failed = result["failed"]
  label = f"{name}: {m['fault_episode0']}"
  files = [
      com_xy(os.path.join(out_dir, "com_xy.png"), traj, 0, E, f"COM path, {label} vs healthy", onset),
      com_deviation(os.path.join(out_dir, "com_deviation.png"), traj, 0, E,
                    f"COM deviation faulty - healthy ({label})", onset, m.get("seed_targets_mm")),
      attitude(os.path.join(out_dir, "attitude.png"), traj, 0, E, f"roll, pitch, heading ({label})", onset),
      joint_velocities(os.path.join(out_dir, "joint_velocities.png"), traj, 0,
                       f"joint angular velocities ({label})", failed, onset),
      joint_velocities(os.path.join(out_dir, "joint_velocities_healthy.png"), traj, E,
                       "joint angular velocities (healthy)", (), None),
  ]
  return files
