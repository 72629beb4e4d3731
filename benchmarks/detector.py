"""Fault detector benchmark: accuracy, delay and false alarms of `mjx_quad.detect` on rollouts.

Rollouts are native MuJoCo (`evaluation.rollout_native`, CPU) of a shipped policy: every
single-joint fault (12 joints x free/locked) with its onset drawn uniformly in [0.5, 5] s, and
healthy 10 s episodes. The detector sees only what a robot computer has: the action, the
measured joint angles and velocities, and policy.json's action mapping.

Metrics
  correct@200ms   the first detection of the episode names the failed joint and its kind, and comes
                  at t_detect in [onset, onset + 0.2 s] (a detection before the onset is a false alarm
                  and counts as a miss)
  delay           t_detect - onset of the correct detections (the onset itself lies between two
                  control samples, so 0 < delay; the first sample after onset is at most 25 ms later)
  false alarms    detections on healthy robots (healthy episodes, and fault episodes before their
                  onset), per robot-hour of healthy walking while the robot is up (samples after a
                  fall are not counted as walking)

    python benchmarks/detector.py                       # generate (cached) + evaluate, ~8 min on 2 cores
    python benchmarks/detector.py --episodes 4 --healthy 16 --json /tmp/det.json   # small

Measured numbers: docs/detector.md.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any, Dict, List

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mjx_quad import detect, robot  # noqa: E402

KINDS = ("free", "locked")


def conditions(seed: int, episodes: int, onset_range=(0.5, 5.0)) -> List[Dict[str, Any]]:
  """episodes x (12 joints x 2 kinds) fault specs with onsets drawn uniformly in onset_range."""
  rng = np.random.default_rng(seed)
  out = []
  for e in range(episodes):
    for j, name in enumerate(robot.JOINT_NAMES):
      for kind in KINDS:
        on = float(np.round(rng.uniform(*onset_range), 3))
        out.append({"spec": f"{name}:{kind}@{on:g}", "joint": j, "kind": kind, "onset": on})
  return out


def generate(policy: str, seed: int, episodes: int, healthy: int, cache: str,
             fault_s: float = 6.0, healthy_s: float = 10.0, batch: int = 48) -> Dict[str, np.ndarray]:
  """Native rollouts (cached in `cache`, an .npz): fault episodes fault_s long, healthy healthy_s."""
  if cache and os.path.exists(cache):
    d = np.load(cache, allow_pickle=False)
    return {k: d[k] for k in d.files}
  from mjx_quad import evaluation as ev, faults
  lp = ev.load(policy)
  nr = ev.NativeRobot(lp)
  conds = conditions(seed, episodes)
  out: Dict[str, List[np.ndarray]] = {"joint_pos": [], "joint_vel": [], "action": [], "fell": []}
  groups = [([c["spec"] for c in conds], fault_s), (["none"] * healthy, healthy_s)]
  res = {}
  for gi, (specs, dur) in enumerate(groups):
    steps = int(round(dur / lp.control_dt))
    parts = {k: [] for k in out}
    for s in range(0, len(specs), batch):
      chunk = specs[s:s + batch]
      keys = ev.start_keys(seed * 1000 + gi * 100 + s // batch, len(chunk))
      f = ev.stack_faults([faults.parse(x) for x in chunk])
      t0 = time.time()
      tr = ev.rollout_native(lp, keys, f, steps, native=nr)
      print(f"  rollout {gi}:{s // batch}: {len(chunk)} robots x {dur:g} s in {time.time() - t0:.1f} s",
            file=sys.stderr, flush=True)
      for k in parts:
        parts[k].append(tr[k].astype(np.float32 if k != "fell" else bool))
    for k in parts:
      res[f"{('fault', 'healthy')[gi]}_{k}"] = np.concatenate(parts[k]) if parts[k] else np.zeros(0)
  res["fault_joint"] = np.array([c["joint"] for c in conds], np.int32)
  res["fault_kind"] = np.array([KINDS.index(c["kind"]) for c in conds], np.int32)
  res["fault_onset"] = np.array([c["onset"] for c in conds], np.float64)
  res["control_dt"] = np.float64(lp.control_dt)
  if cache:
    os.makedirs(os.path.dirname(os.path.abspath(cache)), exist_ok=True)
    np.savez_compressed(cache, **res)
  return res


def _traj(data, group, b):
  return {"joint_pos": data[f"{group}_joint_pos"][b], "joint_vel": data[f"{group}_joint_vel"][b],
          "action": data[f"{group}_action"][b]}


def _up_s(fell: np.ndarray, dt: float, until_s: float = np.inf) -> float:
  """Walking time (s) of one robot before its first fall and before until_s."""
  idx = np.flatnonzero(fell)
  end = (idx[0] if idx.size else fell.shape[0] - 1) * dt
  return float(min(end, until_s))


def evaluate(data: Dict[str, np.ndarray], meta: dict, window_s: float = 0.2,
             config: detect.DetectorConfig = detect.DetectorConfig()) -> Dict[str, Any]:
  dt = float(data["control_dt"])
  rows = {f"{n}:{k}": {"n": 0, "correct": 0, "delays": [], "wrong": []}
          for n in robot.JOINT_NAMES for k in KINDS}
  fa, fa_events, healthy_s = 0, [], 0.0
  nf = data["fault_joint"].shape[0]
  for b in range(nf):
    j, kind, on = int(data["fault_joint"][b]), KINDS[int(data["fault_kind"][b])], float(data["fault_onset"][b])
    dets = detect.detect_trajectory(_traj(data, "fault", b), meta, config=config)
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
  nh = data["healthy_joint_pos"].shape[0] if data["healthy_joint_pos"].size else 0
  for b in range(nh):
    up = _up_s(data["healthy_fell"][b], dt)
    healthy_s += up
    for dd in detect.detect_trajectory(_traj(data, "healthy", b), meta, config=config):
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
      "episodes": n, "window_s": window_s, "accuracy": correct / max(n, 1), "accuracy_per_kind": per_kind,
      "mean_delay_s": float(np.mean(delays)) if delays else None,
      "median_delay_s": float(np.median(delays)) if delays else None,
      "p95_delay_s": float(np.percentile(delays, 95)) if delays else None,
      "false_alarms": fa, "healthy_robot_hours": hours,
      "false_alarms_per_robot_hour": fa / hours if hours > 0 else None,
      "false_alarm_events": fa_events,
      "per_condition": {c: {"n": r["n"], "accuracy": r["correct"] / max(r["n"], 1),
                            "mean_delay_s": float(np.mean(r["delays"])) if r["delays"] else None,
                            "misses": r["wrong"]} for c, r in rows.items()},
  }


def table(res: Dict[str, Any]) -> str:
  lines = [f"{'condition':14s} {'n':>4s} {'correct':>8s} {'delay ms':>9s}  misses"]
  for c, r in res["per_condition"].items():
    dl = "-" if r["mean_delay_s"] is None else f"{1e3 * r['mean_delay_s']:.0f}"
    lines.append(f"{c:14s} {r['n']:4d} {r['accuracy']:8.1%} {dl:>9s}  {'; '.join(r['misses'][:3])}")
  md = res["mean_delay_s"]
  lines.append(f"all: {res['episodes']} fault episodes, correct joint+kind within "
               f"{1e3 * res['window_s']:.0f} ms: {res['accuracy']:.1%} (free {res['accuracy_per_kind']['free']:.1%}, "
               f"locked {res['accuracy_per_kind']['locked']:.1%}), mean delay "
               f"{'-' if md is None else f'{1e3 * md:.0f} ms'}; false alarms {res['false_alarms']} in "
               f"{res['healthy_robot_hours']:.2f} healthy robot-hours = "
               f"{res['false_alarms_per_robot_hour']:.2f} per robot-hour")
  return "\n".join(lines)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--policy", default="policies/random_faults")
  p.add_argument("--seed", type=int, default=2, help="rollout seed (1 was used to tune thresholds)")
  p.add_argument("--episodes", type=int, default=10, help="episodes per fault condition (24 conditions)")
  p.add_argument("--healthy", type=int, default=360, help="healthy 10 s episodes (360 = 1 robot-hour)")
  p.add_argument("--cache", default=None, help="npz cache of the rollouts (default /tmp/mjx_quad_detector_*.npz)")
  p.add_argument("--json", default="out/detector.json")
  a = p.parse_args(argv)
  cache = a.cache or (f"/tmp/mjx_quad_detector_{os.path.basename(os.path.normpath(a.policy))}"
                      f"_s{a.seed}_e{a.episodes}_h{a.healthy}.npz")
  t0 = time.time()
  data = generate(a.policy, a.seed, a.episodes, a.healthy, cache)
  gen_s = time.time() - t0
  with open(os.path.join(a.policy, "policy.json")) as f:
    meta = json.load(f)
  t0 = time.time()
  res = evaluate(data, meta)
  res.update(policy=a.policy, seed=a.seed, backend="mujoco (native, CPU)", generate_s=gen_s,
             evaluate_s=time.time() - t0, config=detect.DetectorConfig().__dict__)
  print(table(res))
  if a.json:
    os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
    with open(a.json, "w") as f:
      json.dump(res, f, indent=1)
    print(f"wrote {a.json}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
