"""The recipe grid's table from benchmarks/gpu/recipe_grid.sh's runs, as Markdown rows.

  python benchmarks/gpu/summarize_grid.py [--plot PNG] NAME=RUN_DIR [NAME=RUN_DIR ...]

RUN_DIR is one variant's train.py output (main_job.sh's main/s0/: sweep.json, metrics.jsonl or, as
docs/results keeps it, metrics.jsonl.gz). Per
configuration of each run (a population shares the card; the row names how many learners did): how
many of its seeds met the gait stop, the env steps per learner and the wall-clock (compile
included) to it, median [min, max] over its seeds, the env steps to its first eval at >= 95 % on
every case, and the run's env steps per second per learner from its first to its last training
log record (evals between them included). A seed that never got there counts as later than the run's end ("> its last env steps /
wall-clock"), so a median is a lower bound where more than half of the seeds lack a value.
--plot: the eval's worst-case success (median over a configuration's seeds) against env steps per
learner, one line per configuration.
"""
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)
from benchmarks.jsonl import open_jsonl  # noqa: E402
from benchmarks.spread import censored, fmt  # noqa: E402


def _load(run_dir):
  """(the learners of its sweep.json, its metrics.jsonl records, the learners by configuration)."""
  with open(os.path.join(run_dir, "sweep.json")) as f:
    learners = json.load(f)["learners"]
  with open_jsonl(os.path.join(run_dir, "metrics.jsonl")) as f:  # or metrics.jsonl.gz
    recs = [json.loads(line) for line in f if line.strip()]
  groups = {}
  for l in learners:
    groups.setdefault(l["config"], []).append(l)
  return learners, recs, groups


def run_rows(name, run_dir, threshold=0.95):
  learners, recs, groups = _load(run_dir)
  train = [r for r in recs if not r.get("eval")]
  evals = [r for r in recs if r.get("eval")]
  if len(train) < 2:
    raise SystemExit(f"summarize_grid: {run_dir!r} has fewer than 2 training records")
  rate = (train[-1]["env_steps"] - train[0]["env_steps"]) / (train[-1]["wall_s"] - train[0]["wall_s"])
  last = max(r["env_steps"] for r in recs)
  end_s = max(r["wall_s"] for r in recs)
  P = len(learners)
  first_ok = {}
  for e in evals:
    for i, s in enumerate(e["learners"]):
      if i not in first_ok and (s.get("min_success") or 0.0) >= threshold:
        first_ok[i] = e["env_steps"]
  rows = []
  for label, ls in groups.items():
    met = [l for l in ls if l["env_steps_to_gait"] is not None]
    steps = censored([l["env_steps_to_gait"] for l in ls])
    wall = censored([l["time_to_gait_s"] for l in ls])
    first = censored([first_ok.get(l["learner"]) for l in ls])
    rows.append({"run": name, "config": label, "learners": P, "seeds": len(ls), "met": len(met),
                 "env_steps": steps, "wall_s": wall, "first_ok": first, "rate_per_learner": rate,
                 "text": f"| {name} | {label} | {P} | {len(met)}/{len(ls)} | {fmt(steps, 1e-6, ' M', '.2f', last)} | "
                         f"{fmt(wall, 1, ' s', '.0f', end_s)} | {fmt(first, 1e-6, ' M', '.2f', last)} | {rate / 1e3:.0f} k |"})
  return rows


def curves(name, run_dir):
  """Per configuration: (env steps per learner, median over its seeds of the eval's worst-case success)."""
  _, recs, groups = _load(run_dir)
  evals = [r for r in recs if r.get("eval")]
  x = [e["env_steps"] / 1e6 for e in evals]
  out = {}
  for label, ls in groups.items():
    y = [float(np.median([e["learners"][l["learner"]].get("min_success") or 0.0 for l in ls])) for e in evals]
    out[name if len(groups) == 1 else f"{name}: {label}"] = (x, y)
  return out


def plot(path, runs):
  import matplotlib
  matplotlib.use("Agg", force=True)
  import matplotlib.pyplot as plt
  fig, ax = plt.subplots(figsize=(8, 4.5))
  lines = [(label, xy, len(c) > 1) for name, d in runs for c in [curves(name, d)] for label, xy in c.items()]
  colors = plt.get_cmap("tab20")(np.linspace(0, 1, max(len(lines), 2)))
  for (label, (x, y), in_sweep), color in zip(lines, colors):  # a sweep's configurations solid, the rest dashed
    ax.plot(x, y, marker="o", ms=3, lw=1.2, ls="-" if in_sweep else "--", color=color, label=label)
  ax.axhline(0.95, color="k", ls=":", lw=1)
  ax.set_xlabel("env steps per learner (M)")
  ax.set_ylabel("gait eval worst-case success\n(median over 3 seeds)")
  ax.grid(alpha=0.3)
  ax.legend(fontsize=6, ncol=2)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def main(args):
  plot_path = None
  if args[:1] == ["--plot"]:
    if len(args) < 2:
      raise SystemExit("summarize_grid: --plot needs a PNG path")
    plot_path, args = args[1], args[2:]
  if not args:
    raise SystemExit(__doc__)
  runs = []
  for a in args:
    name, sep, d = a.partition("=")
    if not sep:
      raise SystemExit(f"summarize_grid: expected NAME=RUN_DIR, got {a!r}")
    runs.append((name, d))
  print("| run | configuration | learners on the card | met the gait stop | env steps to it (per learner) "
        "| wall-clock to it | env steps to the first eval >= 95 % | env steps/s per learner |")
  print("| --- | --- | --- | --- | --- | --- | --- | --- |")
  for name, d in runs:
    for r in run_rows(name, d):
      print(r["text"])
  if plot_path:
    plot(plot_path, runs)


if __name__ == "__main__":
  main(sys.argv[1:])
