#!/usr/bin/env python
"""Per-class success curves of a run's gait evals: does longer training lose some fault classes?

  python benchmarks/plot_eval_curves.py RUN_DIR                     # writes RUN_DIR/eval_curves.png
  python benchmarks/plot_eval_curves.py RUN_DIR/metrics.jsonl -o curves.png --panels median
  python benchmarks/plot_eval_curves.py RUN_DIR --table curves.txt  # also the numbers as text

Reads the gait evals of a training run's metrics.jsonl (records with "eval": true; a resumed run's
later segments are joined end to end: benchmarks/jsonl.joined_wall_s) and plots, against
wall-clock seconds since the start, each learner's success on each double-fault pair class
('double/<legs>:<kinds>/success': front / rear / side / diagonal legs, colour; free+free /
free+locked / locked+locked, line style), the mean over the 24 eval pairs and the mean over the 25
single-fault cases (black). `--panels learners`: one panel per learner; `median`: one panel, the
median over learners at each eval; `both` (default): the learners' panels and the median's.
Each class in the gait eval is 2 pairs x the run's eval episodes (16 by default: 32 episodes, so
one episode moves a class by 3 points). The table (`--table`, or stdout with `--table -`) gives,
per series, the median over learners at its best eval, at the last eval and the last minus best,
and each learner's best and last.
A missing or unreadable file, a line that is not JSON, or a run without gait evals gives one line
'plot_eval_curves: ...' and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Dict, List

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)

from benchmarks.jsonl import joined_wall_s, open_jsonl  # noqa: E402
from benchmarks.plot import palette_png  # noqa: E402

RELATIONS = ("front", "rear", "side", "diagonal")   # mjx_quad/evaluate/pairs.py's order
KIND_PAIRS = ("free+free", "free+locked", "locked+locked")
COLORS = {"front": "C0", "rear": "C1", "side": "C2", "diagonal": "C3"}
STYLES = {"free+free": "-", "free+locked": "--", "locked+locked": ":"}
SUMMARY = (("single/mean_success", "single faults: mean of 25", dict(color="k", lw=2.2)),
           ("double/mean_success", "pairs: mean of 24", dict(color="0.45", lw=2.2, ls="-.")))


class CurveError(Exception):
  pass


def load(path: str) -> List[dict]:
  """The gait-eval records of a metrics.jsonl (or of RUN_DIR/metrics.jsonl; either may be gzipped,
  `metrics.jsonl.gz`), each with `t`: the cumulative wall-clock s over resumed segments."""
  if os.path.isdir(path):
    path = os.path.join(path, "metrics.jsonl")
  try:
    with open_jsonl(path) as f:
      path = f.name  # the file read: RUN_DIR/metrics.jsonl.gz where only that exists
      lines = f.readlines()
  except (OSError, EOFError) as e:
    raise CurveError(f"cannot read {path}: {e.strerror or e}")
  recs = []  # (line number, record, wall_s)
  for n, line in enumerate(lines, 1):
    if not line.strip():
      continue
    try:
      r = json.loads(line)
      recs.append((n, r, float(r["wall_s"])))
    except (ValueError, KeyError, TypeError) as e:
      raise CurveError(f"{path} line {n} is not a metrics record ({type(e).__name__}: {e})")
  evals = []
  for (n, r, _), t in zip(recs, joined_wall_s(w for _, _, w in recs)):
    if r.get("eval"):
      if not isinstance(r.get("learners"), list) or not r["learners"]:
        raise CurveError(f"{path} line {n}: a gait eval without learners")
      evals.append(dict(r, t=t))
  if not evals:
    raise CurveError(f"{path} has no gait evals (records with \"eval\": true)")
  return evals


def series(evals: List[dict]) -> Dict[str, np.ndarray]:
  """{metric key: [evals, learners] success (NaN where an eval lacks it)} for the pair classes
  and the summary means that the run's evals carry."""
  keys = [f"double/{r}:{k}/success" for r in RELATIONS for k in KIND_PAIRS] + [k for k, _, _ in SUMMARY]
  P = len(evals[0]["learners"])
  out = {}
  for key in keys:
    if not any(key in L for r in evals for L in r["learners"]):
      continue
    a = np.full((len(evals), P), np.nan)
    for i, r in enumerate(evals):
      for j, L in enumerate(r["learners"][:P]):
        v = L.get(key)
        a[i, j] = float(v) if isinstance(v, (int, float)) else np.nan
    out[key] = a
  if not out:
    raise CurveError("its gait evals carry no single/double success (not a --fault random run?)")
  return out


def _label(key: str) -> str:
  return key[len("double/"):-len("/success")] if key.endswith("/success") else key


def _draw(ax, t, s: Dict[str, np.ndarray], col, title: str) -> None:
  """One panel: column `col` of each series (an int: that learner; 'median': over learners)."""
  pick = (lambda a: np.nanmedian(a, axis=1)) if col == "median" else (lambda a: a[:, col])
  for key, label, style in SUMMARY:
    if key in s:
      ax.plot(t, 100 * pick(s[key]), "o", ms=3, label=label, zorder=3, **style)
  for key, a in s.items():
    if key.startswith("double/") and key != "double/mean_success":
      rel, kinds = _label(key).split(":")
      ax.plot(t, 100 * pick(a), marker=".", ms=3, lw=1.1, color=COLORS[rel], ls=STYLES[kinds],
              label=f"{rel} {kinds}")
  ax.axhline(95, color="k", lw=0.6, alpha=0.5)
  ax.set_title(title, fontsize=10)
  ax.set_ylim(-3, 103)
  ax.grid(alpha=0.3)
  ax.set_ylabel("gait eval success (%)")


def plot(evals: List[dict], path: str, panels: str = "both", title: str = "") -> str:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  s = series(evals)
  t = np.array([r["t"] for r in evals])
  P = len(evals[0]["learners"])
  cols = ([] if panels == "median" else list(range(P))) + ([] if panels == "learners" or P == 1 else ["median"])
  cols = cols or [0]  # one learner: its own panel is its median
  nc = 1 if len(cols) == 1 else 2
  nr = -(-len(cols) // nc)
  fig, axes = plt.subplots(nr, nc, figsize=(6.2 * nc, 3.3 * nr + 1.2), sharex=True, sharey=True, squeeze=False)
  for ax, c in zip(axes.flat, cols):
    _draw(ax, t, s, c, f"median over {P} learners" if c == "median" else f"learner {c}")
  for ax in list(axes.flat)[len(cols):]:
    ax.set_visible(False)
  for ax in axes[-1]:
    ax.set_xlabel("wall-clock since the start (s)")
  handles, labels = axes[0, 0].get_legend_handles_labels()
  fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=7.5, frameon=False)
  fig.suptitle(title or "gait eval success per pair class over training (line at 95 %)", fontsize=11)
  fig.tight_layout(rect=(0, 0.7 / (3.3 * nr + 1.2), 1, 1))
  fig.savefig(path, dpi=80)
  plt.close(fig)
  palette_png(path)
  return path


def table(evals: List[dict]) -> str:
  """Per series, the median over learners: its best eval (value at s), the last eval, last - best;
  then each learner's value at its own best eval and at the last one."""
  s = series(evals)
  t = [r["t"] for r in evals]
  P = len(evals[0]["learners"])
  lines = [f"median over {P} learner(s) of the gait eval success, {len(t)} evals {t[0]:.0f}..{t[-1]:.0f} s; "
           "per learner: best -> last (%)",
           f"{'series':26s} {'best':>5s} {'at s':>6s} {'last':>5s} {'last-best':>9s}  per learner"]
  for key, a in s.items():
    med = np.nanmedian(a, axis=1)
    if not np.isfinite(med).any():
      continue
    b = int(np.nanargmax(med))
    own = " ".join(f"{100 * np.nanmax(a[:, j]):.0f}->{100 * a[-1, j]:.0f}" for j in range(P))
    lines.append(f"{_label(key):26s} {100 * med[b]:4.0f}% {t[b]:6.0f} {100 * med[-1]:4.0f}% "
                 f"{100 * (med[-1] - med[b]):+8.0f}  {own}")
  return "\n".join(lines)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("metrics", help="a run directory or its metrics.jsonl (or metrics.jsonl.gz)")
  p.add_argument("-o", "--out", default=None, help="PNG path [default: eval_curves.png beside metrics.jsonl]")
  p.add_argument("--panels", choices=("learners", "median", "both"), default="both")
  p.add_argument("--title", default="")
  p.add_argument("--table", default=None, metavar="TXT", help="also write the best/last table ('-': stdout)")
  a = p.parse_args(argv)
  try:
    evals = load(a.metrics)
    src = a.metrics if os.path.isdir(a.metrics) else os.path.dirname(os.path.abspath(a.metrics))
    out = plot(evals, a.out or os.path.join(src, "eval_curves.png"), a.panels, a.title)
    if a.table:
      text = table(evals)
      if a.table == "-":
        print(text)
      else:
        with open(a.table, "w") as f:
          f.write(text + "\n")
  except CurveError as e:
    print(f"plot_eval_curves: {e}", file=sys.stderr)
    return 2
  except OSError as e:
    print(f"plot_eval_curves: cannot write {e.filename or a.out}: {e.strerror or e}", file=sys.stderr)
    return 2
  print(f"wrote {out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
