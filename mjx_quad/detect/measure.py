"""Measuring the fault detector (`mjx_quad.detect.detector`) on rollouts of a policy: accuracy per
condition, delay after the onset, false alarms per healthy robot-hour.

* `conditions`: every single-joint fault (12 joints x free/locked) x episodes, each with its onset
  drawn uniformly in a range.
* `generate`: the fault episodes and healthy episodes rolled out on either backend ('mujoco':
  native, CPU, in chunks; 'mjx': ONE batched rollout of all robots with a stacked FaultState, as
  `eval_scenarios.run_matrix` does). Both backends get the same start keys.
* `evaluate` (= `run_detector` + `score`) and `table`.

The detector sees only what a robot computer has: the action, the measured joint angles and
velocities, and policy.json's action mapping.

Metrics
  correct     the first detection of the episode names the failed joint and its kind, and comes at
              t_detect in [onset, onset + window_s] (a detection before the onset is a false alarm
              and counts as a miss)
  delay       t_detect - onset of the correct detections (the onset lies between two control
              samples, so 0 < delay; the first sample after onset is at most one control step later)
  false alarm a detection on a healthy robot (a healthy episode, or a fault episode before its
              onset), at most one per episode, counted per robot-hour of healthy walking while the
              robot is up (samples after a fall are not walking)
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from mjx_quad.detect import detector as detect
from mjx_quad.sim import robot

KINDS = ("free", "locked")
DEFAULT_ONSET_S = (0.5, 5.0)  # onsets of the fault episodes: uniform in this range
KEY_CHUNK = 48                # start keys are drawn per chunk of this many robots (both backends)
DATA_KEYS = ("joint_pos", "joint_vel", "action", "fell")
DEFINITIONS = {
    "accuracy": "share of fault episodes whose first detection names the failed joint and its kind at "
                "onset <= t_detect <= onset + window_s",
    "delay_s": "t_detect - onset of the correct detections",
    "false_alarms": "detections on healthy robots (healthy episodes; fault episodes before their onset), "
                    "at most one per episode",
    "healthy_robot_hours": "walking time of healthy robots (healthy episodes, fault episodes before their "
                           "onset) up to a fall",
}


def conditions(seed: int, episodes: int, onset_range=DEFAULT_ONSET_S) -> List[Dict[str, Any]]:
  """episodes x (12 joints x 2 kinds) fault specs with onsets drawn uniformly in onset_range."""
  rng = np.random.default_rng(seed)
  out = []
  for e in range(episodes):
    for j, name in enumerate(robot.JOINT_NAMES):
      for kind in KINDS:
        on = float(np.round(rng.uniform(*onset_range), 3))
        out.append({"spec": f"{name}:{kind}@{on:g}", "joint": j, "kind": kind, "onset": on})
  return out


def _keys(seed: int, group: int, n: int) -> np.ndarray:
  from mjx_quad import evaluate as ev
  parts = [ev.start_keys(seed * 1000 + group * 100 + c // KEY_CHUNK, min(KEY_CHUNK, n - c))
           for c in range(0, n, KEY_CHUNK)]
  return np.concatenate(parts) if parts else np.zeros((0, 2), np.uint32)


def generate(lp, conds: Sequence[Dict[str, Any]], healthy: int, *, seed: int, backend: str = "mujoco",
             fault_s: float = 6.0, healthy_s: float = 10.0, init_noise: Optional[float] = None,
             batch: int = KEY_CHUNK, log: Callable[[str], None] = lambda s: None) -> Dict[str, np.ndarray]:
  """Rollouts of the fault episodes (`conds`, fault_s long) and `healthy` healthy ones (healthy_s)
  -> {fault_|healthy_}{joint_pos, joint_vel, action, fell}, fault_joint/kind/onset, control_dt.

  'mujoco' rolls `batch` robots at a time; 'mjx' rolls all robots in one jitted call for the
  longer duration and cuts the shorter group (the rollout is deterministic, so that is the
  shorter rollout)."""
  from mjx_quad import evaluate as ev
  from mjx_quad.sim import faults
  dt = lp.control_dt
  groups = [("fault", [c["spec"] for c in conds], int(round(fault_s / dt))),
            ("healthy", ["none"] * healthy, int(round(healthy_s / dt)))]
  res: Dict[str, np.ndarray] = {}

  def put(name, tr, steps):
    for k in DATA_KEYS:
      v = np.asarray(tr[k])[:, :steps + (k != "action")]
      res[f"{name}_{k}"] = v.astype(bool if k == "fell" else np.float32)

  if backend == "mjx":
    specs = [s for _, sp, _ in groups for s in sp]
    tr: Dict[str, np.ndarray] = {}
    if specs:
      steps = max(st for _, sp, st in groups if sp)
      keys = np.concatenate([_keys(seed, gi, len(sp)) for gi, (_, sp, _) in enumerate(groups)])
      t0 = time.time()
      tr = ev.rollout(lp, keys, ev.stack_faults([faults.parse(x) for x in specs]), steps, "mjx", init_noise)
      log(f"  mjx rollout: {len(specs)} robots x {steps * dt:g} s in {time.time() - t0:.1f} s (incl. compile)")
    b = 0
    for name, sp, st in groups:
      put(name, {k: tr[k][b:b + len(sp)] for k in DATA_KEYS} if sp else _empty(st), st)
      b += len(sp)
  elif backend == "mujoco":
    nr = ev.NativeRobot(lp)
    for gi, (name, sp, st) in enumerate(groups):
      keys = _keys(seed, gi, len(sp))
      parts = []
      for s in range(0, len(sp), batch):
        chunk, t0 = sp[s:s + batch], time.time()
        f = ev.stack_faults([faults.parse(x) for x in chunk])
        parts.append(ev.rollout_native(lp, keys[s:s + batch], f, st, init_noise, native=nr))
        log(f"  rollout {gi}:{s // batch}: {len(chunk)} robots x {st * dt:g} s in {time.time() - t0:.1f} s")
      put(name, {k: np.concatenate([p[k] for p in parts]) for k in DATA_KEYS} if parts else _empty(st), st)
  else:
    raise ValueError(f"unknown backend {backend!r}; expected 'mjx' or 'mujoco'")
  res["fault_joint"] = np.array([c["joint"] for c in conds], np.int32)
  res["fault_kind"] = np.array([KINDS.index(c["kind"]) for c in conds], np.int32)
  res["fault_onset"] = np.array([c["onset"] for c in conds], np.float64)
  res["control_dt"] = np.float64(dt)
  return res


def _empty(steps: int) -> Dict[str, np.ndarray]:
  nj = robot.NUM_JOINTS
  return {"joint_pos": np.zeros((0, steps + 1, nj)), "joint_vel": np.zeros((0, steps + 1, nj)),
          "action": np.zeros((0, steps, nj)), "fell": np.zeros((0, steps + 1), bool)}


# ============================================================================ scoring
def _traj(data, group, b):
  return {k: data[f"{group}_{k}"][b] for k in ("joint_pos", "joint_vel", "action")}


def _count(data, group) -> int:
  v = data[f"{group}_joint_pos"]
  return v.shape[0] if v.size else 0


def run_detector(data: Dict[str, np.ndarray], meta: dict, config: detect.DetectorConfig = detect.DetectorConfig()
                 ) -> Tuple[List[List[detect.Detection]], List[List[detect.Detection]]]:
  """The detections of every fault episode and every healthy episode of `generate`'s data."""
  return tuple([detect.detect_trajectory(_traj(data, g, b), meta, config=config) for b in range(_count(data, g))]
               for g in ("fault", "healthy"))


def _up_s(fell: np.ndarray, dt: float, until_s: float = np.inf) -> float:
  """Walking time (s) of one robot before its first fall and before until_s."""
  idx = np.flatnonzero(fell)
  end = (idx[0] if idx.size else fell.shape[0] - 1) * dt
  return float(min(end, until_s))


def _stat(x: List[float], f) -> Optional[float]:
  return float(f(x)) if x else None


def score(data: Dict[str, np.ndarray], fault_dets: Sequence[Sequence[detect.Detection]],
          healthy_dets: Sequence[Sequence[detect.Detection]], window_s: float = 0.2) -> Dict[str, Any]:
  """Accuracy, delays and false alarms of the detections (see the module docstring)."""
  dt = float(data["control_dt"])
  rows = {f"{n}:{k}": {"n": 0, "correct": 0, "delays": [], "wrong": []}
          for n in robot.JOINT_NAMES for k in KINDS}
  fa, fa_events, healthy_s = 0, [], 0.0
  for b, dets in enumerate(fault_dets):
    j, kind, on = int(data["fault_joint"][b]), KINDS[int(data["fault_kind"][b])], float(data["fault_onset"][b])
    row = rows[f"{robot.JOINT_NAMES[j]}:{kind}"]
    row["n"] += 1
    healthy_s += _up_s(data["fault_fell"][b], dt, on)
    first = dets[0] if dets else None
    if first is not None and first.t_detect < on:
      fa += 1
      fa_events.append({"episode": f"fault {b}", "t": first.t_detect, "joint": first.joint_name,
                        "kind": first.kind})
      row["wrong"].append(f"false alarm before onset: {first.joint_name}:{first.kind}@{first.t_detect:.3f}")
      continue
    if (first is not None and first.joint == j and first.kind == kind
        and first.t_detect <= on + window_s + 1e-9):
      row["correct"] += 1
      row["delays"].append(first.t_detect - on)
    else:
      row["wrong"].append("none" if first is None else
                          f"{first.joint_name}:{first.kind}@{first.t_detect - on:+.3f}")
  for b, dets in enumerate(healthy_dets):
    up = _up_s(data["healthy_fell"][b], dt)
    healthy_s += up
    for dd in dets:
      if dd.t_detect <= up:
        fa += 1
        fa_events.append({"episode": f"healthy {b}", "t": dd.t_detect, "joint": dd.joint_name,
                          "kind": dd.kind})
        break  # a detector latches: one alarm per episode at most
  n = sum(r["n"] for r in rows.values())
  correct = sum(r["correct"] for r in rows.values())
  delays = [d for r in rows.values() for d in r["delays"]]
  per_kind = {k: (sum(r["correct"] for c, r in rows.items() if c.endswith(k))
                  / max(1, sum(r["n"] for c, r in rows.items() if c.endswith(k)))) for k in KINDS}
  hours = healthy_s / 3600.0
  return {
      "episodes": n, "healthy_episodes": len(healthy_dets), "window_s": window_s,
      "accuracy": correct / max(n, 1), "accuracy_per_kind": per_kind,
      "mean_delay_s": _stat(delays, np.mean), "median_delay_s": _stat(delays, np.median),
      "p95_delay_s": _stat(delays, lambda x: np.percentile(x, 95)),
      "false_alarms": fa, "healthy_robot_hours": hours,
      "false_alarms_per_robot_hour": fa / hours if hours > 0 else None,
      "false_alarm_events": fa_events,
      "per_condition": {c: {"n": r["n"], "accuracy": r["correct"] / max(r["n"], 1),
                            "mean_delay_s": _stat(r["delays"], np.mean), "misses": r["wrong"]}
                        for c, r in rows.items()},
  }


def evaluate(data: Dict[str, np.ndarray], meta: dict, window_s: float = 0.2,
             config: detect.DetectorConfig = detect.DetectorConfig()) -> Dict[str, Any]:
  """Runs the detector (config) over `generate`'s data and scores it; adds the config."""
  res = score(data, *run_detector(data, meta, config), window_s=window_s)
  res["config"] = dataclasses.asdict(config)
  return res


def table(res: Dict[str, Any]) -> str:
  lines = [f"{'condition':14s} {'n':>4s} {'correct':>8s} {'delay ms':>9s}  misses"]
  for c, r in res["per_condition"].items():
    dl = "-" if r["mean_delay_s"] is None else f"{1e3 * r['mean_delay_s']:.0f}"
    lines.append(f"{c:14s} {r['n']:4d} {r['accuracy']:8.1%} {dl:>9s}  {'; '.join(r['misses'][:3])}")
  md, rate = res["mean_delay_s"], res["false_alarms_per_robot_hour"]
  lines.append(f"all: {res['episodes']} fault episodes, correct joint+kind within "
               f"{1e3 * res['window_s']:.0f} ms: {res['accuracy']:.1%} (free {res['accuracy_per_kind']['free']:.1%}, "
               f"locked {res['accuracy_per_kind']['locked']:.1%}), mean delay "
               f"{'-' if md is None else f'{1e3 * md:.0f} ms'}; false alarms {res['false_alarms']} in "
               f"{res['healthy_robot_hours']:.3f} healthy robot-hours = "
               f"{'-' if rate is None else f'{rate:.2f}'} per robot-hour")
  return "\n".join(lines)
