"""The double-fault matrix: two joints on different legs fail, each at its own onset.

Every unordered pair of joints on two different legs (54 joint pairs) x both kinds of each joint
(free / locked) = 216 conditions, plus healthy, each over the same `episodes` random starts, all
in one batch on either backend. Success is reported per condition and per **pair class**:

    relation  how the two legs sit: front (FR+FL), rear (RR+RL), side (FR+RR, FL+RL),
              diagonal (FR+RL, FL+RR)
    kinds     free+free, free+locked, locked+locked

i.e. 4 x 3 = 12 classes ("diagonal:free+locked", ...). Episode e's two onsets are drawn once (in
--onset's range, independently for the lower and the higher joint index) and shared by every
condition: a paired comparison, as in the single-fault matrix.

The gait eval inside training samples the same classes (`gait_pair_cases`): for a 'random' run
that lets two or more joints fail, GAIT_PAIRS_PER_CLASS pairs of each class, drawn once from a
fixed seed, each joint with its own onset in the run's random-onset range, as fault specs.
"""
from __future__ import annotations

import itertools
import os
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from mjx_quad.sim import robot
from mjx_quad.evaluate.metrics import COM_SOURCE, episode_metrics, summarize
from mjx_quad.evaluate.rollout_mjx import LoadedPolicy
from mjx_quad.evaluate.scenarios import (MIN_SPEED_MPS, EvalError, check_onset, onset_range, rollout,
                                     start_keys, steps_for)
from mjx_quad.sim.faults import KINDS, LEG_OF

RELATIONS = ("front", "rear", "side", "diagonal")
KIND_PAIRS = ("free+free", "free+locked", "locked+locked")
_RELATION = {frozenset(("FR", "FL")): "front", frozenset(("RR", "RL")): "rear",
             frozenset(("FR", "RR")): "side", frozenset(("FL", "RL")): "side",
             frozenset(("FR", "RL")): "diagonal", frozenset(("FL", "RR")): "diagonal"}
Condition = Tuple[int, str, int, str]  # (joint a, kind a, joint b, kind b), a < b, different legs
GAIT_PAIRS_PER_CLASS = 2  # the gait eval's double-fault cases: 2 x 12 classes = 24
GAIT_PAIR_SEED = 54       # their draw: fixed, so every eval of every run checks the same pairs
GAIT_ONSET_MARGIN_S = 1.0  # their onsets end this long before the episode does (a fault that
                           # strikes, not one past the end of a range like 0..12 s)


def leg_of(j: int) -> str:
  return robot.LEGS[LEG_OF[j]]


def pair_conditions() -> List[Condition]:
  """The 216 double faults, ordered by joint a, joint b, kind a, kind b."""
  n = robot.NUM_JOINTS
  return [(a, ka, b, kb) for a, b in itertools.combinations(range(n), 2) if leg_of(a) != leg_of(b)
          for ka in KINDS for kb in KINDS]


def pair_spec(c: Condition) -> str:
  a, ka, b, kb = c
  return f"{robot.JOINT_NAMES[a]}:{ka},{robot.JOINT_NAMES[b]}:{kb}"


def pair_class(c: Condition) -> str:
  a, ka, b, kb = c
  return f"{_RELATION[frozenset((leg_of(a), leg_of(b)))]}:{'+'.join(sorted((ka, kb)))}"


def class_conditions() -> Dict[str, List[Condition]]:
  """Each pair class (RELATIONS x KIND_PAIRS order) -> its conditions, in pair_conditions order."""
  out: Dict[str, List[Condition]] = {f"{r}:{k}": [] for r in RELATIONS for k in KIND_PAIRS}
  for c in pair_conditions():
    out[pair_class(c)].append(c)
  return out


def trains_pairs(cfg) -> bool:
  """Whether a 'random' run's sampler (a FaultConfig) lets two joints fail together: max_joints
  >= 2 and eligible joints on two legs or more (the sampler's cap, faults.sample)."""
  legs = {leg_of(robot.joint_index(j)) for j in cfg.joints} if cfg.joints else set(robot.LEGS)
  return min(cfg.max_joints, len(legs)) >= 2


def gait_pair_cases(onset_range_s: Tuple[float, float], episode_s: float,
                    per_class: int = GAIT_PAIRS_PER_CLASS, seed: int = GAIT_PAIR_SEED) -> List[str]:
  """The gait eval's double faults: per class (RELATIONS x KIND_PAIRS order) `per_class` distinct
  pairs drawn from `seed`, each joint's onset uniform in onset_range_s (its top capped at
  GAIT_ONSET_MARGIN_S before the episode's end, not below its bottom), rounded to 1 ms, as fault
  specs ('FR_knee:free@1.234,RL_hip:locked@0.5'; no '@' at onset 0). The pairs do not depend on
  the onset range (their own random stream)."""
  lo, hi = float(onset_range_s[0]), float(onset_range_s[1])
  hi = max(lo, min(hi, episode_s - GAIT_ONSET_MARGIN_S))
  pick = np.random.default_rng([seed, 0x9a1])
  when = np.random.default_rng([seed, 0x0e5])
  cases = []
  for conds in class_conditions().values():
    for i in pick.choice(len(conds), size=per_class, replace=False):
      a, ka, b, kb = conds[i]
      t = [min(max(round(lo + (hi - lo) * u, 3), lo), hi) for u in when.random(2)]
      cases.append(",".join(f"{robot.JOINT_NAMES[j]}:{k}" + (f"@{t_:g}" if t_ > 0 else "")
                            for j, k, t_ in ((a, ka, t[0]), (b, kb, t[1]))))
  return cases


def case_class(spec: str) -> Optional[str]:
  """The pair class of a fault spec of two joints on different legs ('FR_knee:free@1,RL_hip:locked'
  -> 'diagonal:free+locked'); None for any other spec ('none', one joint, three, one leg)."""
  parts = [p.split("@")[0].strip() for p in spec.split(",")]
  if len(parts) != 2 or any(p.count(":") != 1 for p in parts):
    return None
  (ja, ka), (jb, kb) = [(n.strip(), k.split("=")[0].strip()) for n, k in (p.split(":") for p in parts)]
  if ja not in robot.JOINT_NAMES or jb not in robot.JOINT_NAMES or {ka, kb} - set(KINDS):
    return None
  a, b = robot.joint_index(ja), robot.joint_index(jb)
  return None if leg_of(a) == leg_of(b) else pair_class((a, ka, b, kb))


def pair_onsets(onset_s, seed: int, episodes: int) -> np.ndarray:
  """[episodes, 2] onsets (joint a, joint b): fixed, or drawn uniformly in [lo, hi] from `seed`."""
  lo, hi = onset_range(onset_s)
  u = np.random.default_rng([seed, 0xd0b1e]).random((episodes, 2)) if hi > lo else np.zeros((episodes, 2))
  return (lo + (hi - lo) * u).astype(np.float32)


def pair_faults(conds: List[Condition], onsets: np.ndarray):
  """A batched FaultState: healthy x E, then every condition x E (robot = s * E + e)."""
  from mjx_quad.sim import faults
  E, n = len(onsets), robot.NUM_JOINTS
  N = (1 + len(conds)) * E
  free, locked = np.zeros((N, n), bool), np.zeros((N, n), bool)
  onset = np.full((N, n), np.inf, np.float32)
  for s, (a, ka, b, kb) in enumerate(conds, start=1):
    rows = slice(s * E, (s + 1) * E)
    for j, k, col in ((a, ka, 0), (b, kb, 1)):
      (free if k == "free" else locked)[rows, j] = True
      onset[rows, j] = onsets[:, col]
  return faults.FaultState(free=free, locked=locked, onset_s=onset,
                           lock_angle=np.full((N, n), np.nan, np.float32))


def run_double_matrix(lp: LoadedPolicy, *, episodes: int = 4, seed: int = 0, backend: str = "mjx",
                      duration_s: Optional[float] = None, init_noise: Optional[float] = None,
                      onset_s=0.0) -> Dict[str, Any]:
  """Healthy + the 216 double faults, each over the same `episodes` starts, in ONE batch."""
  if episodes < 1:
    raise EvalError(f"--episodes must be >= 1, got {episodes!r}")
  steps = steps_for(lp, duration_s)
  check_onset(onset_s, steps * lp.control_dt, f"double-fault onset {onset_s!r} s")
  conds, E = pair_conditions(), episodes
  onsets = pair_onsets(onset_s, seed, E)
  keys = start_keys(seed, E)
  traj = rollout(lp, np.tile(keys, (1 + len(conds), 1)), pair_faults(conds, onsets), steps, backend, init_noise)
  dt = lp.control_dt
  healthy = summarize([episode_metrics(traj, e, None, dt) for e in range(E)])
  v_h = healthy["mean_speed_mps"]
  rel = lambda v: (v / v_h) if abs(v_h) >= MIN_SPEED_MPS else None  # noqa: E731
  pairs, members = {}, {f"{r}:{k}": [] for r in RELATIONS for k in KIND_PAIRS}
  for s, c in enumerate(conds, start=1):
    row = summarize([episode_metrics(traj, s * E + e, e, dt) for e in range(E)])
    row.update(speed_rel_healthy=rel(row["mean_speed_mps"]), pair_class=pair_class(c))
    pairs[pair_spec(c)] = row
    members[row["pair_class"]].append(pair_spec(c))
  classes = {name: _aggregate(pairs, specs, rel) for name, specs in members.items()}
  noise = lp.env_config.init_noise if init_noise is None else init_noise
  return {
      "metrics": {
          "policy": os.path.abspath(lp.path), "policy_fault": lp.meta.get("fault"), "backend": backend,
          "episodes": E, "seed": seed, "init_noise": noise,
          "onset_s": list(onset_range(onset_s)) if np.ndim(onset_s) else onset_s,
          "onsets_s": onsets.tolist(), "steps": steps, "control_dt": dt, "duration_s": steps * dt,
          "com_source": COM_SOURCE,
          "definitions": {
              "pair_class": "relation of the two legs (front FR+FL, rear RR+RL, side FR+RR/FL+RL, "
                            "diagonal FR+RL/FL+RR) : the two kinds",
              "success_rate": "share of episodes without a fall over the whole duration (class: over "
                              "all episodes of its conditions)",
              "speed_rel_healthy": "mean speed over episodes / the healthy robot's (class: of the pooled "
                                   "episodes); null if the healthy robot does not walk",
              "onsets_s": "per start, the onsets of the lower- and the higher-index joint",
          },
          "healthy": healthy,
          "success_rate": float(np.mean([r["success_rate"] for r in pairs.values()])),
          "classes": classes,
          "pairs": pairs,
      },
      "traj": traj,
  }


def _aggregate(pairs: Dict[str, Dict[str, Any]], specs: List[str], rel) -> Dict[str, Any]:
  rows = [pairs[s] for s in specs]
  worst = min(specs, key=lambda s: pairs[s]["success_rate"])
  v = float(np.mean([r["mean_speed_mps"] for r in rows]))
  return {"conditions": len(rows), "episodes": int(sum(r["episodes"] for r in rows)),
          "success_rate": float(np.mean([r["success_rate"] for r in rows])),
          "mean_speed_mps": v, "speed_rel_healthy": rel(v),
          "worst": worst, "worst_success_rate": pairs[worst]["success_rate"]}


def double_table(metrics: Dict[str, Any]) -> str:
  h = metrics["healthy"]
  lines = [f"double-fault matrix (216 pairs x {metrics['episodes']} starts, {metrics['duration_s']:g} s, "
           f"{metrics['backend']}): success {metrics['success_rate']:.0%} over all pairs; healthy: success "
           f"{h['success_rate']:.0%}, v {h['mean_speed_mps']:.3f} m/s",
           f"{'legs':9s} | " + " | ".join(f"{k:^19s}" for k in KIND_PAIRS),
           f"{'':9s} | " + " | ".join(f"{'succ':>5s} {'v/v_h':>5s} {'worst':>7s}" for _ in KIND_PAIRS)]
  lines.append("-" * len(lines[-1]))
  for r in RELATIONS:
    cells = []
    for k in KIND_PAIRS:
      c = metrics["classes"][f"{r}:{k}"]
      v = "-" if c["speed_rel_healthy"] is None else f"{c['speed_rel_healthy']:.2f}"
      cells.append(f"{c['success_rate']:5.0%} {v:>5s} {c['worst_success_rate']:7.0%}")
    lines.append(f"{r:9s} | " + " | ".join(cells))
  return "\n".join(lines)
