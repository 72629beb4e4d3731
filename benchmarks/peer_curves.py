"""How the peers suite reads its runs: a method's learning curve (`Curve`: eval return and gait
success at each evaluation, training rates), the comparison at a common return level (`compare`),
and the merge of runs from consecutive device calls (`merge`). Pure bookkeeping over the points
`benchmarks/peers.py` records; no training here."""
from __future__ import annotations

import dataclasses
import types
from typing import Any, Callable, Dict, List

import numpy as np

from benchmarks import peer_gait
from mjx_quad.evaluate import gait as gait_eval


@dataclasses.dataclass
class Curve:
  """(seconds since start, env steps, eval return, gait fields) at each evaluation, and training rates."""
  method: str
  num_envs: int
  points: List[Dict[str, float]] = dataclasses.field(default_factory=list)
  epoch_sps: List[float] = dataclasses.field(default_factory=list)  # env steps/s, per epoch
  stop: str = ""
  config: Dict[str, Any] = dataclasses.field(default_factory=dict)

  def record(self, t: float, env_steps: int, metrics: Dict[str, Any], say: Callable[[str], None]) -> None:
    """One evaluation point from a GaitEvaluator's metrics."""
    p = {"t": t, "env_steps": int(env_steps),
         "eval_return": float(metrics.get("eval/episode_reward", float("nan"))), **peer_gait.point(metrics)}
    if "eval/epoch_eval_time" in metrics:  # Brax's return eval, its compile included at the first
      p["return_eval_s"] = float(metrics["eval/epoch_eval_time"])
    self.points.append(p)
    say(f"    {self.method:9s} t={t:7.1f}s steps={p['env_steps']:>11,d} eval_return={p['eval_return']:8.3f} "
        f"gait={p.get('gait_success', float('nan')):4.0%} at {p.get('gait_speed', float('nan')):.3f} m/s")

  @classmethod
  def from_row(cls, row: Dict[str, Any]) -> "Curve":
    """The curve a peer row was summarised from (epoch_sps empty for rows from before it was kept)."""
    return cls(method=row["method"], num_envs=row["num_envs"], points=list(row["curve"]),
               epoch_sps=list(row.get("epoch_sps", [])), stop=row.get("stop", ""),
               config=dict(row.get("config", {})))

  def summary(self, levels: Dict[str, float], gait: gait_eval.GaitEval) -> Dict[str, Any]:
    rets = [p["eval_return"] for p in self.points]
    # the first epoch's rate includes compilation: report the later ones where there are any
    steady = self.epoch_sps[1:] or self.epoch_sps
    out = {"row": "peer", "method": self.method, "num_envs": self.num_envs,
           "env_steps_per_s": float(np.median(steady)) if steady else float("nan"),
           "sps_includes_compile": len(self.epoch_sps) < 2,
           "evals": len(self.points), "best_return": max(rets) if rets else float("nan"),
           "final_return": rets[-1] if rets else float("nan"),
           "env_steps": self.points[-1]["env_steps"] if self.points else 0,
           "wall_s": self.points[-1]["t"] if self.points else float("nan"),
           "stop": self.stop, "curve": self.points, "epoch_sps": self.epoch_sps, "config": self.config}
    for name, level in levels.items():  # the first eval at the level: its time and its env steps
      first = next((p for p in self.points if p["eval_return"] >= level), None)
      out[f"time_to_{name}_s"] = None if first is None else first["t"]
      out[f"env_steps_to_{name}"] = None if first is None else first["env_steps"]
    out.update(peer_gait.summary(self.points, gait))
    return out


def compare(curves: List[Curve], target: float, gait: gait_eval.GaitEval) -> List[Dict[str, Any]]:
  """Summaries with the time each method took to reach (a) the documented target return and
  (b) the best return that EVERY method reached ('common'), the fair "same return" level, and
  (c) the gait eval's success level ('gait').

  'common' is only set when it lies above every method's first eval return: a level that some
  method's untrained policy already scores says nothing about learning (H200, 120 s each: SAC's
  best, -64, was below ours' untrained -22); so a method with a single eval (its best is its
  start) leaves it unset. Each row carries `start_return` (its first eval)."""
  bests = [max(p["eval_return"] for p in c.points) for c in curves if c.points]
  starts = [c.points[0]["eval_return"] for c in curves if c.points]
  levels = {"target": target}
  if bests and min(bests) > max(starts):
    levels["common"] = min(bests)
  rows = [c.summary(levels, gait) for c in curves]
  for r, c in zip(rows, curves):
    r["target_return"] = target
    r["common_return"] = levels.get("common")
    r["start_return"] = c.points[0]["eval_return"] if c.points else None
  return rows


def merge(rows: List[Dict[str, Any]]) -> List[Dict[str, Any]]:
  """Peer rows of several runs (e.g. ours + SAC in one device call, PPO in the next, same machine)
  compared again as one run: per robot count, the 'common' level and every time_to_* recomputed
  by `compare` from the stored curves. Each method once per robot count."""
  out = []
  for n in sorted({r["num_envs"] for r in rows}):
    group = [r for r in rows if r["num_envs"] == n]
    methods = [r["method"] for r in group]
    if len(set(methods)) != len(methods):
      raise ValueError(f"peers at {n} robots: a method appears twice ({sorted(methods)})")
    targets = {r["target_return"] for r in group}
    cases = {tuple(r["gait_cases"]) for r in group}
    episodes = {r["gait_episodes"] for r in group}
    if len(targets) != 1 or len(cases) != 1 or len(episodes) != 1:
      raise ValueError(f"peers at {n} robots were not judged alike: target returns {sorted(targets)}, "
                       f"gait cases {sorted(cases)}, gait episodes {sorted(episodes)}")
    budgets = {r.get("budget_s") for r in group}
    if len(budgets) != 1:
      raise ValueError(f"peers at {n} robots had different budgets ({sorted(budgets, key=str)} s)")
    gait = types.SimpleNamespace(cases=list(cases.pop()), episodes=episodes.pop())
    merged = compare([Curve.from_row(r) for r in group], targets.pop(), gait)
    # the levels' outputs come anew from the merged comparison; everything else (rates, curve) is the row's own
    level = lambda k: k.startswith(("time_to_", "env_steps_to_")) or k.endswith("_return")
    out += [dict({k: v for k, v in r.items() if not level(k)}, **{k: v for k, v in m.items() if level(k)})
            for r, m in zip(group, merged)]
  return out
