"""Populations: the sweep spec, the learners it makes, and the ranking of what they did.

A sweep spec names hyperparameters (`mjx_quad.agent.hparams` fields) and their values:

  on the command line   "tau=0.005,0.02,0.1;gamma=0.97,0.99"       (grid: every combination)
  as a JSON file        {"grid": {"tau": [0.005, 0.1]}, "seeds": 3}
                        {"members": [{"tau": 0.1, "seed": 0}, {"critic_lr": 1e-3}]}

Every configuration runs with `seeds` seeds (base_seed, base_seed+1, ...), the same
seeds for every configuration, so configurations are compared on common starts.
`results` turns a finished run into the sweep.json dict: per learner its
hyperparameters, seed, time to gait and best eval; per configuration the median
and [min, max] over its seeds (from IQM_MIN_SEEDS seeds on also the interquartile mean with a
95 % bootstrap interval, as rliable reports); `table` prints it ranked (time to gait first).
"""
from __future__ import annotations

import itertools
import json
import math
import os
from typing import Any, Dict, List, Sequence

import numpy as np

from mjx_quad.agent import hparams
from mjx_quad.train.state import Member


def parse_sweep(spec: str, seeds: int = 1, base_seed: int = 0) -> List[Member]:
  """Members of a sweep spec (a string or the path of a JSON file), `seeds` seeds each."""
  if seeds < 1:
    raise ValueError(f"--seeds must be >= 1, got {seeds!r}")
  configs: List[Dict[str, float]]
  explicit_seeds = {}
  if spec.strip().endswith(".json") or os.path.isfile(spec):
    try:
      with open(spec) as f:
        d = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
      raise ValueError(f"sweep file {spec!r}: {e}") from None
    if not isinstance(d, dict) or not ({"grid", "members"} & set(d)):
      raise ValueError(f"sweep file {spec!r}: needs a 'grid' or a 'members' entry")
    seeds = int(d.get("seeds", seeds))
    if "members" in d:
      configs = []
      for i, m in enumerate(d["members"]):
        m = dict(m)
        if "seed" in m:
          explicit_seeds[i] = int(m.pop("seed"))
        configs.append(m)
    else:
      configs = _grid({k: list(v) if isinstance(v, list) else [v] for k, v in d["grid"].items()})
  else:
    grid = {}
    for part in filter(None, (p.strip() for p in spec.split(";"))):
      name, sep, values = part.partition("=")
      if not sep or not values.strip():
        raise ValueError(f"sweep entry {part!r}: expected name=v1,v2,...")
      try:
        grid[name.strip()] = [float(v) for v in values.split(",")]
      except ValueError:
        raise ValueError(f"sweep entry {part!r}: values must be numbers") from None
    configs = _grid(grid)
  out = []
  for i, c in enumerate(configs):
    for name, v in c.items():
      hparams.validate(name, v)
    if i in explicit_seeds:
      out.append(Member(explicit_seeds[i], tuple(sorted((k, float(v)) for k, v in c.items()))))
      continue
    for s in range(seeds):
      out.append(Member(base_seed + s, tuple(sorted((k, float(v)) for k, v in c.items()))))
  if not out:
    raise ValueError(f"sweep {spec!r} makes no learners")
  return out


def _grid(grid: Dict[str, list]) -> List[Dict[str, float]]:
  names = list(grid)
  return [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))] or [{}]


def seeds_only(population: int, base_seed: int = 0) -> List[Member]:
  """P learners of the same configuration, seeds base_seed .. base_seed + P - 1."""
  if population < 1:
    raise ValueError(f"--population must be >= 1, got {population!r}")
  return [Member(base_seed + i) for i in range(population)]


def members_to_json(members: Sequence[Member]) -> list:
  return [{"seed": m.seed, "overrides": dict(m.overrides)} for m in members]


def members_from_json(d: list) -> List[Member]:
  return [Member(int(m["seed"]), tuple(sorted((k, float(v)) for k, v in m["overrides"].items())))
          for m in d]


def _label(overrides) -> str:
  return ",".join(f"{k}={v:g}" for k, v in overrides) or "(defaults)"


IQM_MIN_SEEDS = 4      # the interquartile mean needs a middle half to average
BOOTSTRAP_REPS = 2000


def iqm(a: Sequence[float]) -> float:
  """Interquartile mean as rliable computes it (scipy.stats.trim_mean(a, 0.25)): the mean after
  cutting int(n / 4) values from each end of the sorted values."""
  x = np.sort(np.asarray(a, np.float64))
  k = int(0.25 * len(x))
  return float(np.mean(x[k:len(x) - k]))


def iqm_ci(a: Sequence[float], reps: int = BOOTSTRAP_REPS, seed: int = 0) -> List[float]:
  """95 % percentile-bootstrap interval of the IQM (seeds resampled with replacement)."""
  x = np.asarray(a, np.float64)
  rng = np.random.default_rng(seed)
  boots = [iqm(x[rng.integers(0, len(x), len(x))]) for _ in range(reps)]
  return [float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))]


def spread(values: Sequence[float]) -> Dict[str, Any]:
  """median / min / max / n over the finite values (None: no value), plus the IQM and its bootstrap
  interval from IQM_MIN_SEEDS values on."""
  a = np.asarray([v for v in values if v is not None and math.isfinite(v)], np.float64)
  if not len(a):
    return {"median": None, "min": None, "max": None, "n": 0}
  out = {"median": float(np.median(a)), "min": float(a.min()), "max": float(a.max()), "n": int(len(a))}
  if len(a) >= IQM_MIN_SEEDS:
    out.update(iqm=iqm(a), iqm_ci95=iqm_ci(a))
  return out


def results(trainer, gait, configs: Dict[str, Any], wall_s: float, stop_reason: str) -> Dict[str, Any]:
  """The run's result dict (sweep.json for a population, result.json for one learner)."""
  learners = []
  for i, m in enumerate(trainer.members):
    best = gait.best[i]
    reached = gait.reached[i]
    learners.append({"learner": i, "seed": m.seed, "overrides": dict(m.overrides), "config": _label(m.overrides),
                     "time_to_gait_s": reached["wall_s"] if reached else None,
                     "env_steps_to_gait": reached["env_steps"] if reached else None,
                     "best": best})
  by_cfg: Dict[str, list] = {}
  for r in learners:
    by_cfg.setdefault(r["config"], []).append(r)
  groups = []
  for label, rs in by_cfg.items():
    groups.append({
        "config": label, "overrides": rs[0]["overrides"], "seeds": [r["seed"] for r in rs],
        "reached": sum(r["time_to_gait_s"] is not None for r in rs),
        "time_to_gait_s": spread([r["time_to_gait_s"] for r in rs]),
        "env_steps_to_gait": spread([r["env_steps_to_gait"] for r in rs]),
        "best_min_success": spread([r["best"]["summary"]["min_success"] if r["best"] else None for r in rs]),
    })
  inf = float("inf")
  groups.sort(key=lambda g: (-g["reached"], g["time_to_gait_s"]["median"] or inf,
                             -(g["best_min_success"]["median"] or 0.0)))
  return {"stop_reason": stop_reason, "wall_s": wall_s, "configs": configs,
          "cases": trainer.gait.cases, "best_learner": gait.best_learner(),
          "learners": learners, "ranking": groups}


def table(result: Dict[str, Any]) -> str:
  """The ranking as a fixed-width text table."""
  def fmt(s, spec):
    return "-" if s["median"] is None else f"{s['median']:{spec}} [{s['min']:{spec}}, {s['max']:{spec}}]"
  def fmt_iqm(s):
    return f"{s['iqm']:.2f} [{s['iqm_ci95'][0]:.2f}, {s['iqm_ci95'][1]:.2f}]" if "iqm" in s else "-"
  rows = [f"{'rank':>4} {'configuration':<44} {'reached':>7} {'time to gait s (median [min, max])':>36} "
          f"{'best worst-case success':>26} {'its IQM [95% CI]':>20}"]
  for k, g in enumerate(result["ranking"]):
    rows.append(f"{k + 1:>4} {g['config'][:44]:<44} {g['reached']:>3}/{len(g['seeds']):<3} "
                f"{fmt(g['time_to_gait_s'], '.0f'):>36} {fmt(g['best_min_success'], '.2f'):>26} "
                f"{fmt_iqm(g['best_min_success']):>20}")
  return "\n".join(rows)
