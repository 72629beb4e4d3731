"""Following a command schedule (`eval.py --commands SCHEDULE`): a policy trained with velocity
commands (EnvConfig.commands) plays a fixed schedule of (vx, vy, yaw rate) segments, healthy and
under each single fault, and is scored per segment.

Schedule grammar: segments `vx,vy,yaw@t` separated by `;`, t the segment's start in s (the first at
0, ascending), vx / vy in m/s (forward / left, the torso's heading frame), yaw in rad/s
(counter-clockwise). `standard` is STANDARD: forward, stop, turn left, sideways, backward, turn
right, 4 s each. A command outside the policy's trained ranges is clipped to them, with a note that
names it. The schedule runs until --duration, by default its last start + 4 s.

Per robot and segment (`tracking`): the RMS error of the heading-frame forward and sideways speed
and of the gyro's yaw rate against the command, over the segment's samples after its first
SETTLE_S s (the response to a step in the command), while the robot is up; NaN for a segment it
did not finish upright; and the COM's largest along- and cross-track distance from the path the
segment's command drives from the robot's pose after SETTLE_S (`path_deviation`). Per case: the
no-fall rate and each segment's RMS errors and deviations, the means over the robots that finished
it. Cases (mjx_quad/evaluate/robustness.py's): healthy + the 24 single faults at onset 0 and at a
mid onset (--onset, default 2..20 s: inside the standard schedule), or healthy + the faults named
with --fault.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from mjx_quad.evaluate.metrics import quat_to_rpy_np
from mjx_quad.evaluate.rollout_mjx import LoadedPolicy
from mjx_quad.evaluate.scenarios import EvalError, rollout, start_keys, steps_for

STANDARD = "0.3,0,0@0; 0,0,0@4; 0,0,0.5@8; 0,0.15,0@12; -0.2,0,0@16; 0,0,-0.5@20"
STANDARD_NAMES = ("forward", "stop", "turn left", "sideways", "backward", "turn right")
SEGMENT_S = 4.0      # how long the last segment holds when no --duration is given
SETTLE_S = 1.0       # the part of each segment not scored: the response to the command's step
DEFAULT_ONSET_S = (2.0, 20.0)
AXES = ("vx", "vy", "yaw_rate")


def parse_schedule(text: str, commands) -> Tuple[Tuple[Tuple[float, float, float, float], ...], List[str]]:
  """(schedule ((t, vx, vy, yaw), ...), notes) from the grammar above, clipped to `commands`'
  (the policy's CommandConfig) ranges; EvalError naming a malformed segment."""
  if commands is None:
    raise EvalError("--commands needs a policy trained with velocity commands (train.py --preset joystick "
                    "or --commands default --reward command)")
  src = STANDARD if text.strip() == "standard" else text
  segs = [s.strip() for s in src.split(";") if s.strip()]
  if not segs:
    raise EvalError(f"--commands {text!r} has no segment; give 'vx,vy,yaw@t; ...' or 'standard'")
  out, notes = [], []
  lo, hi = commands.lows, commands.highs
  for i, seg in enumerate(segs):
    try:
      cmd, at = seg.split("@")
      vals = [float(x) for x in cmd.split(",")]
      t = float(at)
    except ValueError:
      raise EvalError(f"--commands segment {i + 1} {seg!r} is not 'vx,vy,yaw@t'") from None
    if len(vals) != 3 or not all(np.isfinite(vals + [t])):
      raise EvalError(f"--commands segment {i + 1} {seg!r} needs 3 finite numbers and a finite start time")
    if (i == 0 and t != 0.0) or (i and t <= out[-1][0]):
      raise EvalError(f"--commands segment {i + 1} {seg!r}: the first segment starts at 0 and the starts "
                      f"ascend")
    for j, name in enumerate(AXES):
      c = min(max(vals[j], lo[j]), hi[j])
      if c != vals[j]:
        notes.append(f"--commands segment {i + 1} {seg!r}: {name} {vals[j]:g} is outside the trained range "
                     f"[{lo[j]:g}, {hi[j]:g}]: clipped to {c:g}")
        vals[j] = c
    out.append((t, *vals))
  return tuple(out), notes


def with_schedule(lp: LoadedPolicy, schedule) -> LoadedPolicy:
  """The policy with its env's commands replaced by the schedule (what both backends then play)."""
  env = dataclasses.replace(lp.env_config, commands=dataclasses.replace(lp.env_config.commands,
                                                                         schedule=tuple(schedule)))
  return dataclasses.replace(lp, env_config=env)


def commanded(schedule, t: np.ndarray) -> np.ndarray:
  """[T, 3] the schedule's command at each time of t (as mjx_quad.sim.commands.schedule_at)."""
  sched = np.asarray(schedule, np.float64)
  i = np.clip(np.searchsorted(sched[:, 0], t + 1e-3, side="right") - 1, 0, len(sched) - 1)
  return sched[i, 1:]


def measured(traj: Dict[str, np.ndarray]) -> np.ndarray:
  """[B, T, 3] heading-frame forward and sideways speed and the gyro's yaw rate of each sample."""
  yaw = quat_to_rpy_np(traj["qpos"][..., 3:7])[..., 2]
  vx, vy = traj["qvel"][..., 0], traj["qvel"][..., 1]
  c, s = np.cos(yaw), np.sin(yaw)
  return np.stack([c * vx + s * vy, c * vy - s * vx, traj["qvel"][..., 5]], axis=-1)


def tracking(traj: Dict[str, np.ndarray], schedule, end_s: float, settle_s: float = SETTLE_S) -> np.ndarray:
  """[B, S, 3] RMS error per robot, segment and axis (module docstring); NaN where not finished upright."""
  t = traj["t"]
  err = measured(traj) - commanded(schedule, t)[None]
  starts = [seg[0] for seg in schedule] + [end_s]
  B, S = err.shape[0], len(schedule)
  out = np.full((B, S, 3), np.nan)
  for k in range(S):
    scored = (t >= starts[k] + settle_s - 1e-9) & (t < starts[k + 1] - 1e-9)
    done = t <= min(starts[k + 1], t[-1]) + 1e-9
    if not scored.any():
      continue
    for b in range(B):
      if traj["valid"][b][done].all():
        out[b, k] = np.sqrt(np.mean(np.square(err[b][scored]), axis=0))
  return out


def commanded_path(p0: np.ndarray, yaw0: float, cmd, tau: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
  """([T, 2] positions, [T] headings) that the command (vx, vy, yaw rate) drives in times tau from the
  pose (p0, yaw0): the heading turns at the yaw rate, the position moves at (vx, vy) in the turning
  heading frame (an arc; a line where the yaw rate is 0)."""
  vx, vy, w = (float(c) for c in cmd)
  psi = yaw0 + w * tau
  if abs(w) < 1e-9:
    ix, iy = np.cos(yaw0) * tau, np.sin(yaw0) * tau  # the integrals of cos psi and sin psi
  else:
    ix, iy = (np.sin(psi) - np.sin(yaw0)) / w, (np.cos(yaw0) - np.cos(psi)) / w
  return np.stack([p0[0] + vx * ix - vy * iy, p0[1] + vx * iy + vy * ix], axis=-1), psi


def path_deviation(traj: Dict[str, np.ndarray], schedule, end_s: float, settle_s: float = SETTLE_S) -> np.ndarray:
  """[B, S, 2] per robot and segment: the largest along-track and cross-track distance (m) of the COM
  from the path the segment's command drives (commanded_path) from the robot's COM and heading at the
  segment's first scored sample (after settle_s), over its scored samples, in the commanded heading's
  frame; NaN where the robot did not finish the segment upright. On a straight segment these are the
  seed's COM deviations in x and y, measured against the command instead of a healthy robot."""
  t, com = traj["t"], traj["com"][..., :2]
  yaw = quat_to_rpy_np(traj["qpos"][..., 3:7])[..., 2]
  starts = [seg[0] for seg in schedule] + [end_s]
  B, S = com.shape[0], len(schedule)
  out = np.full((B, S, 2), np.nan)
  for k in range(S):
    idx = np.flatnonzero((t >= starts[k] + settle_s - 1e-9) & (t < starts[k + 1] - 1e-9))
    done = t <= min(starts[k + 1], t[-1]) + 1e-9
    if idx.size == 0:
      continue
    tau = t[idx] - t[idx[0]]
    for b in range(B):
      if not traj["valid"][b][done].all():
        continue
      want, psi = commanded_path(com[b, idx[0]], float(yaw[b, idx[0]]), schedule[k][1:], tau)
      e = com[b, idx] - want
      along = e[:, 0] * np.cos(psi) + e[:, 1] * np.sin(psi)
      cross = e[:, 1] * np.cos(psi) - e[:, 0] * np.sin(psi)
      out[b, k] = np.max(np.abs(along)), np.max(np.abs(cross))
  return out


def run_commands(lp: LoadedPolicy, schedule, *, episodes: int = 4, seed: int = 0, backend: str = "mujoco",
                 duration_s: Optional[float] = None, init_noise: Optional[float] = None,
                 mid_onset_s=DEFAULT_ONSET_S, only: Optional[Sequence[str]] = None) -> Dict[str, Any]:
  """The schedule played by every case x episode; the metrics of the module docstring."""
  from mjx_quad.evaluate import robustness
  end_s = schedule[-1][0] + SEGMENT_S if duration_s is None else float(duration_s)
  steps = steps_for(lp, end_s)
  if schedule[-1][0] >= steps * lp.control_dt:
    raise EvalError(f"--commands' last segment starts at {schedule[-1][0]:g} s, after the {end_s:g} s run")
  specs = robustness.case_specs(mid_onset_s, only)
  fault, mid = robustness.case_faults(mid_onset_s, seed, episodes, only)
  keys = np.tile(start_keys(seed, episodes), (len(specs), 1))
  played = with_schedule(lp, schedule)
  traj = rollout(played, keys, fault, steps, backend, init_noise)
  rms = tracking(traj, schedule, steps * lp.control_dt)
  dev = path_deviation(traj, schedule, steps * lp.control_dt)
  fell = traj["fell"].any(axis=1)
  cases = {}
  for i, spec in enumerate(specs):
    sl = slice(i * episodes, (i + 1) * episodes)
    r = rms[sl]
    ok = ~np.isnan(r[..., 0])
    d = dev[sl] * 1e3
    seg = [{AXES[a]: (float(np.nanmean(r[:, k, a])) if ok[:, k].any() else None) for a in range(3)}
           | {f"max_{ax}_mm": (float(np.nanmean(d[:, k, j])) if ok[:, k].any() else None)
              for j, ax in enumerate(("dx", "dy"))}
           | {"robots": int(ok[:, k].sum())} for k in range(len(schedule))]
    cases[spec] = {"no_fall": float(1.0 - fell[sl].mean()), "segments": seg,
                   "rms": {AXES[a]: (float(np.nanmean(r[..., a])) if ok.any() else None) for a in range(3)}}
  return {"policy": lp.path, "backend": backend, "episodes": episodes, "seed": seed,
          "schedule": [list(s) for s in schedule], "duration_s": steps * lp.control_dt, "settle_s": SETTLE_S,
          "mid_onsets_s": mid.tolist(), "cases": cases, "definitions": __doc__.split("\n\n")[2].strip(),
          "traj": traj}


def table(m: Dict[str, Any]) -> str:
  """Per case: no fall, and the RMS errors over the segments (vx / vy m/s, yaw rad/s)."""
  names = [f"{s[1]:+.2f},{s[2]:+.2f},{s[3]:+.2f}@{s[0]:g}" for s in m["schedule"]]
  lines = [f"command schedule ({m['backend']}, {m['episodes']} starts per case, {m['duration_s']:g} s, "
           f"first {m['settle_s']:g} s of each segment not scored): RMS error vx / vy m/s, yaw rad/s",
           "segments: " + "; ".join(f"[{k}] {n}" for k, n in enumerate(names)),
           f"{'case':<22} {'no fall':>8}  " + "  ".join(f"{'[' + str(k) + ']':>17}" for k in range(len(names)))]

  def fmt(x):
    return "  -  " if x is None else f"{x:.3f}"

  for spec, c in m["cases"].items():
    cells = [f"{fmt(s['vx'])}/{fmt(s['vy'])}/{fmt(s['yaw_rate'])}" for s in c["segments"]]
    lines.append(f"{spec:<22} {100 * c['no_fall']:7.0f}%  " + "  ".join(f"{x:>17}" for x in cells))
  lines.append("COM deviation from the commanded path (path_deviation), max |dx| along / |dy| across, mm:")
  for spec, c in m["cases"].items():
    cells = ["  -  " if s.get("max_dx_mm") is None else f"{s['max_dx_mm']:.0f}/{s['max_dy_mm']:.0f}"
             for s in c["segments"]]
    lines.append(f"{spec:<22} {'':>8}  " + "  ".join(f"{x:>17}" for x in cells))
  return "\n".join(lines)
