#!/usr/bin/env python
"""The peers over seeds: each method's time to the suite's return target and to the gait, median
[min, max] over seeds, and ours / each peer within each run, from several `benchmarks/run.py
--suite peers` JSONs (one seed each: `run.py --seed S`):

  python benchmarks/peer_seeds.py s0.json s1.json s2.json [--json seeds.json]

A seed whose method never got there counts as later than its run's end (`benchmarks/spread.py`:
"> END"), so a median is a lower bound where more than half of the seeds lack a value. A ratio is
the two methods' times within one run (compile and evals inside each method's clock); where only
ours got there it is at most ours' time / the peer's whole run ("< x"), where only the peer did at
least ours' whole run / the peer's time ("> x"); its median [min, max] is over the seeds where both
got there, and its median over every seed is given where the bounds decide it (`median_bounds`:
seed 1 0.64, seed 2 < 0.32, seed 3 0.59 have the median 0.59), else as the range they leave.
Refuses runs of different devices, sizes (--smoke), XLA_FLAGS or options other than the seed, peer
rows of different budgets, robot counts, targets, yardstick compiles (`--peer-eval-compile`) or
(ours) start modes or XLA options, one method twice at one seed, and runs without a peer row
(one-line errors).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, Dict, List, Optional

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)

from benchmarks.merge_peers import from_files, require_same, write_json  # noqa: E402
from benchmarks.spread import censored, fmt  # noqa: E402

OURS = "ours_td3"
TIMES = (("time_to_target_s", "wall_s"), ("time_to_gait_s", "wall_s"), ("env_steps_to_target", "env_steps"))


def _one(rows: List[Dict[str, Any]], key: str) -> Any:
  seen = sorted({json.dumps(r.get(key)) for r in rows})
  if len(seen) != 1:
    raise ValueError(f"the peer rows differ in {key} ({', '.join(seen)}): their times do not compare")
  return rows[0].get(key)


def ratio(ours: Dict[str, Any], peer: Dict[str, Any], key: str) -> Dict[str, Any]:
  """ours[key] / peer[key] of one run: {'value', 'bound'}, bound '=' (both got there), '<' (only
  ours: at most ours / the peer's whole run), '>' (only the peer: at least ours' whole run / the
  peer's time), None with value None (neither)."""
  a, b = ours.get(key), peer.get(key)
  if a is not None and b is not None:
    return {"value": a / b, "bound": "="}
  if a is not None:
    return {"value": a / peer["wall_s"], "bound": "<"}
  if b is not None:
    return {"value": ours["wall_s"] / b, "bound": ">"}
  return {"value": None, "bound": None}


def median_bounds(seeds: List[Dict[str, Any]]) -> Dict[str, float]:
  """The lowest and highest median over every seed that the per-seed `ratio`s allow: '<' x is in
  [0, x], '>' x in [x, inf), a seed where neither got there in [0, inf); the median is monotone in
  each value, so putting every seed at its low (high) end gives the low (high) median. Equal ends:
  the median is known exactly though some seeds are bounds only."""
  if not seeds:
    raise ValueError("no seeds to take a median over")
  lo = [x["value"] if x["bound"] in ("=", ">") else 0.0 for x in seeds]
  hi = [x["value"] if x["bound"] in ("=", "<") else np.inf for x in seeds]
  return {"low": float(np.median(lo)), "high": float(np.median(hi)), "n": len(seeds)}


def _median_text(b: Dict[str, float]) -> str:
  lo, hi, n = b["low"], b["high"], b["n"]
  if lo == hi:
    return f"median over all {n} seeds {lo:.2f}"
  if not np.isfinite(hi):
    return f"median over all {n} seeds > {lo:.2f}" if lo > 0 else f"median over all {n} seeds unknown"
  return f"median over all {n} seeds < {hi:.2f}" if lo == 0 else f"median over all {n} seeds in [{lo:.2f}, {hi:.2f}]"


def summarize(runs: List[Dict[str, Any]]) -> Dict[str, Any]:
  """{"methods": per method its seeds and censored times, "ratios": per peer its per-seed ratios
  and their median over the seeds where both got there ("both") and over every seed ("all",
  `median_bounds`), "text": Markdown lines}."""
  if not runs:
    raise ValueError("no runs to summarise")
  require_same(runs, (("device", "devices"), ("smoke", "sizes (--smoke)"), ("xla_flags", "XLA_FLAGS")))
  strip = [dict(r, meta=dict(r["meta"], options={k: v for k, v in r["meta"].get("options", {}).items()
                                                  if k != "seed"})) for r in runs]
  require_same(strip, (("options", "env/benchmark options (other than --seed)"),))
  per_run, by_method, seen = [], {}, set()
  for r in runs:
    peers = {}
    for row in r["rows"]:
      if row["row"] != "peer":
        continue
      if (row["method"], row["seed"]) in seen:
        raise ValueError(f"{row['method']} appears twice at seed {row['seed']}")
      seen.add((row["method"], row["seed"]))
      peers[row["method"]] = row
      by_method.setdefault(row["method"], []).append(row)
    per_run.append(peers)
  rows = [row for m in by_method.values() for row in m]
  if not rows:
    raise ValueError("none of the runs has a peer row")
  budget, n, target = (_one(rows, k) for k in ("budget_s", "num_envs", "target_return"))
  # the yardstick's first-eval compile (peer_gait compile_parts; rows from before it: serial)
  _one([{"eval_compile": row.get("config", {}).get("eval_compile", "serial")} for row in rows], "eval_compile")
  for ms in by_method.values():  # ours' start mode, XLA options and split iteration set its start-up
    _one([{"start": row.get("config", {}).get("start")} for row in ms], "start")
    _one([{"xla_options": row.get("config", {}).get("xla_options") or []} for row in ms], "xla_options")
    _one([{"split_iteration": bool(row.get("config", {}).get("split_iteration"))} for row in ms], "split_iteration")
  methods = {}
  text = [f"peers over seeds: {n} robots, {budget:.0f} s each, return target {target}",
          "| method | seeds | return target at | env steps to it | gait 95 % at |",
          "| --- | --- | --- | --- | --- |"]
  for m, ms in by_method.items():
    s = {key: censored([row.get(key) for row in ms]) for key, _ in TIMES}
    ends = {key: max(row[end] for row in ms) for key, end in TIMES}
    methods[m] = {"seeds": [row["seed"] for row in ms], **s}
    text.append(f"| {m} | {len(ms)} ({', '.join(str(row['seed']) for row in ms)}) | "
                f"{fmt(s['time_to_target_s'], 1, ' s', '.1f', ends['time_to_target_s'])} | "
                f"{fmt(s['env_steps_to_target'], 1e-6, ' M', '.2f', ends['env_steps_to_target'])} | "
                f"{fmt(s['time_to_gait_s'], 1, ' s', '.1f', ends['time_to_gait_s'])} |")
  ratios = {}
  for peers in per_run:
    if OURS not in peers:
      continue
    for m, row in peers.items():
      if m == OURS:
        continue
      for key in ("time_to_target_s", "time_to_gait_s"):
        one = dict(ratio(peers[OURS], row, key), seed=row["seed"])
        ratios.setdefault(m, {}).setdefault(key, {"seeds": []})["seeds"].append(one)
  for m, by_key in ratios.items():
    for key, r in by_key.items():
      both = [x["value"] for x in r["seeds"] if x["bound"] == "="]
      r["both"] = censored(both) if both else None
      r["all"] = median_bounds(r["seeds"])
      each = ", ".join(f"seed {x['seed']}: " + ("-" if x["value"] is None else
                                                  f"{'' if x['bound'] == '=' else x['bound'] + ' '}{x['value']:.2f}")
                       for x in r["seeds"])
      med = (f"{fmt(r['both'], 1, '', '.2f', 0.0)} over the {len(both)} seed(s) where both got there"
             if both else "no seed where both got there")
      text.append(f"ours / {m}, {key}: {med}; {_median_text(r['all'])} ({each})")
  return {"budget_s": budget, "num_envs": n, "target_return": target, "methods": methods,
          "ratios": ratios, "text": text}


def main(argv: Optional[List[str]] = None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("runs", nargs="+", help="run.py --suite peers --json files, one seed each")
  p.add_argument("--json", default=None, help="write the summary here too")
  a = p.parse_args(argv)
  out = from_files(p, summarize, a.runs)
  print("\n".join(out["text"]))
  if a.json:
    write_json(a.json, dict(out, sources=a.runs))
    print(f"wrote {a.json}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
