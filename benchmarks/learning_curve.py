"""Learning curve of one training run (possibly resumed) from its metrics.jsonl.

  python benchmarks/learning_curve.py RUN_DIR/metrics.jsonl --out curve.png [--json curve.json]

(RUN_DIR/metrics.jsonl.gz, as docs/results keeps the logs, is read too: named, or in place of a
missing metrics.jsonl.)

A resumed run appends to the same metrics.jsonl with its wall clock restarting at 0: segments are
joined end to end, so the x axis is the cumulative wall-clock time of all training processes
(start-up and compilation included). The gait evals (records with "eval": true) get a third
panel: each eval's worst-case success rate (for a population: one line per learner) and, for one
learner, the success rate of each eval case; with policy averaging (--actor-avg) also the online
actor's worst case in the same evals (dashed); for a matrix eval (more than 3 cases) also each
learner's mean success over the cases. Evals that carry the COM deviation from the healthy robot
(com_dx_mm / com_dy_mm, as the gait eval logs them) get a fourth panel: |dx| and |dy| per learner,
log scale, with the seed paper's 8 / 5 mm marked.
"""
import argparse
import json
import os
import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)
from benchmarks.jsonl import joined_wall_s, open_jsonl  # noqa: E402


def load(path):
  with open_jsonl(path) as f:
    rows = [json.loads(line) for line in f]
  for r, t in zip(rows, joined_wall_s(r["wall_s"] for r in rows)):
    r["cum_wall_s"] = t
  return rows


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("metrics")
  p.add_argument("--out", required=True)
  p.add_argument("--json", default=None)
  p.add_argument("--title", default="")
  a = p.parse_args(argv)
  everything = load(a.metrics)
  rows = [r for r in everything if not r.get("eval")]
  evals = [r for r in everything if r.get("eval")]
  t = [r["cum_wall_s"] / 60 for r in rows]
  com = bool(evals) and evals[-1]["learners"][0].get("com_dx_mm") is not None
  panels = 2 + bool(evals) + com
  fig, axes = plt.subplots(panels, 1, figsize=(7, 2.9 * panels), sharex=True)
  ax1, ax2 = axes[0], axes[1]
  def series(key):  # [T] for one learner, [T, P] for a population (one line per learner)
    return np.asarray([np.asarray(r[key], np.float64) for r in rows])

  P = series("recent_return").reshape(len(rows), -1).shape[1] if rows else 1
  names = [None] if P == 1 else [f"learner {i}" for i in range(P)]
  for i, y in enumerate(series("recent_return").reshape(len(rows), P).T):
    ax1.plot(t, y, "o-", ms=3, label=names[i])
  ax1.axhline(25, color="k", ls=":", lw=1, label="largest possible seed return (25)")
  ax1.set_ylabel("mean return, last 100 episodes")
  ax1.legend(fontsize=8)
  ax1.grid(alpha=0.3)
  ax1.set_title(a.title)
  for i, (f, v) in enumerate(zip(series("fall_rate").reshape(len(rows), P).T, series("speed").reshape(len(rows), P).T)):
    who = "" if P == 1 else f" (learner {i})"
    ax2.plot(t, 100 * f, "o-", ms=3, label="falls per 100 robot-steps" + who)
    ax2.plot(t, v, "s-", ms=3, label="mean forward speed (m/s)" + who)
  ax2.legend(fontsize=8)
  ax2.grid(alpha=0.3)
  if evals:
    ax3 = axes[2]
    te = [r["cum_wall_s"] / 60 for r in evals]
    n = len(evals[0]["learners"])
    for i in range(n):
      ax3.plot(te, [100 * r["learners"][i]["min_success"] for r in evals], "o-", ms=3,
               label="worst case" if n == 1 else f"learner {i}: worst case", lw=1.5 if n == 1 else 0.8)
    if len(evals[0]["cases"]) > 3:  # a matrix eval: the worst of 25 cases says little on its own
      for i in range(n):
        ax3.plot(te, [100 * r["learners"][i]["mean_success"] for r in evals], "s-.", ms=3, lw=0.8,
                 label="mean over cases" if n == 1 else f"learner {i}: mean over cases")
    if "online_learners" in evals[0]:
      for i in range(n):
        ax3.plot(te, [100 * r["online_learners"][i]["min_success"] for r in evals], "x--", ms=3, lw=0.8,
                 label="online actor: worst case" if n == 1 else f"learner {i}: online actor")
    if n == 1 and len(evals[0]["cases"]) <= 3:
      for c in evals[0]["cases"]:
        key = c + "/success"
        if key in evals[0]["learners"][0]:
          ax3.plot(te, [100 * r["learners"][0][key] for r in evals], ".:", ms=3, label=c)
    ax3.axhline(95, color="k", ls=":", lw=1, label="gait stop: 95 % twice")
    ax3.set_ylabel("gait eval success (%)")
    ax3.legend(fontsize=8)
    ax3.grid(alpha=0.3)
  if com:  # the gait eval's COM deviation from the healthy robot (the seed's figures: 8 / 5 mm)
    ax4 = axes[3]
    for i in range(n):
      for key, style, axis in (("com_dx_mm", "o-", "x"), ("com_dy_mm", "s--", "y")):
        ax4.plot(te, [r["learners"][i].get(key) or np.nan for r in evals], style, ms=3, lw=0.8,
                 label=f"|d{axis}|" if n == 1 else f"learner {i}: |d{axis}|")
    ax4.axhline(8, color="k", ls=":", lw=1, label="seed: 8 mm (x)")
    ax4.axhline(5, color="k", ls="-.", lw=1, label="seed: 5 mm (y)")
    ax4.set_yscale("log")
    ax4.set_ylabel("eval COM deviation\nfrom healthy (mm)")
    ax4.legend(fontsize=7, ncol=2)
    ax4.grid(alpha=0.3, which="both")
  axes[-1].set_xlabel("wall-clock (min), start-up and compile included")
  fig.tight_layout()
  fig.savefig(a.out, dpi=110)
  if a.json:
    keep = ("cum_wall_s", "env_steps", "recent_return", "fall_rate", "speed", "env_steps_per_s")
    json.dump([{k: r[k] for k in keep} for r in rows], open(a.json, "w"), indent=1)
  print(f"wrote {a.out}")


if __name__ == "__main__":
  main()
