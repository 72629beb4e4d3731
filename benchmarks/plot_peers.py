#!/usr/bin/env python
"""Learning curves of the peers suite from a benchmarks/run.py JSON: return and gait success vs wall clock.

  python benchmarks/plot_peers.py out/peers.json               # writes out/peers_peers.png
  python benchmarks/plot_peers.py out/peers.json -o peers.png

Left: eval return (Brax's evaluator on the common env) vs seconds since each method's start,
compilation and evals included; dashed line at common_return (the best return every method
reached), a marker at each method's time_to_common_s. Right: worst-case gait eval success (%)
vs the same clock; dotted line at the success level (95 %), a marker at each time_to_gait_s.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)

from benchmarks.plot import save  # noqa: E402

LABELS = {"ours_td3": "ours (TD3, default recipe)", "brax_sac": "Brax SAC", "brax_ppo": "Brax PPO"}
COLORS = {"ours_td3": "C2", "brax_sac": "C0", "brax_ppo": "C1"}
MARKERS = {"ours_td3": "o", "brax_sac": "s", "brax_ppo": "D"}


def _num(x) -> float:
  """A curve value as a float; None or anything unplottable becomes NaN (a gap in the line)."""
  return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def _finite(x) -> bool:
  return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def peer_rows(result) -> list:
  rows = result.get("rows") if isinstance(result, dict) else None
  return [r for r in rows or [] if isinstance(r, dict) and r.get("row") == "peer"]


def load(path: str) -> dict:
  """The JSON, or SystemExit naming the file when it can't be read or holds no peer rows."""
  try:
    with open(path) as f:
      result = json.load(f)
  except (OSError, ValueError) as e:
    raise SystemExit(f"plot_peers: cannot read {path}: {e}")
  if not peer_rows(result):
    raise SystemExit(f"plot_peers: {path} has no peer rows (run benchmarks/run.py --suite peers)")
  return result


def curves(row):
  """(t, eval_return, gait success %) lists of one peer row, sorted by t."""
  pts = sorted((p for p in row.get("curve") or [] if _finite(p.get("t"))), key=lambda p: p["t"])
  return ([p["t"] for p in pts], [_num(p.get("eval_return")) for p in pts],
          [100.0 * _num(p.get("gait_success")) for p in pts])


def plot(result, path: str) -> str:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  meta = result.get("meta", {}) or {}
  rows = peer_rows(result)
  fig, (ax_r, ax_g) = plt.subplots(1, 2, figsize=(12, 5), sharex=True)

  common = next((r["common_return"] for r in rows if _finite(r.get("common_return"))), None)
  level = next((r["gait_success_level"] for r in rows if _finite(r.get("gait_success_level"))), 0.95)
  if common is not None:
    ax_r.axhline(common, color="k", ls="--", lw=1, alpha=0.6, label=f"common return {common:.1f}")
  ax_g.axhline(100.0 * level, color="k", ls=":", lw=1, alpha=0.7, label=f"{100.0 * level:.0f} % success")

  for r in rows:
    m = r.get("method", "?")
    label = LABELS.get(m, m)
    style = dict(color=COLORS.get(m), marker=MARKERS.get(m, "x"), ms=4)
    t, ret, gait = curves(r)
    ax_r.plot(t, ret, label=label, **style)
    ax_g.plot(t, gait, label=label, **style)
    tc = r.get("time_to_common_s")
    if _finite(tc) and common is not None:
      ax_r.plot([tc], [common], ls="none", marker="*", ms=14, mec="k", color=style["color"])
    tg = r.get("time_to_gait_s")
    if _finite(tg):
      at = [g for ti, g in zip(t, gait) if ti == tg and math.isfinite(g)]
      ax_g.plot([tg], [at[0] if at else 100.0 * level], ls="none", marker="*", ms=14, mec="k",
                color=style["color"])

  ax_r.set_xlabel("wall clock since the method's start (s, compilation and evals included)")
  ax_g.set_xlabel("wall clock since the method's start (s, compilation and evals included)")
  ax_r.set_ylabel("eval return (common env, deterministic)")
  ax_g.set_ylabel("gait eval success, worst case (%)")
  ax_g.set_ylim(-3, 103)
  ax_r.set_title("return  (* = time to common return)", fontsize=10)
  ax_g.set_title(f"gait  (* = time to {100.0 * level:.0f} % success)", fontsize=10)
  for ax in (ax_r, ax_g):
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")

  sizes = sorted({r["num_envs"] for r in rows if _finite(r.get("num_envs"))})
  robots = " / ".join(str(int(n)) for n in sizes) or "?"
  title = f"mjx_quad peers at {robots} robots"
  if meta.get("device"):
    title += f" on {meta['device']}"
  if meta.get("smoke"):
    title += "  [SMOKE: meaningless numbers]"
  fig.suptitle(title)
  return save(fig, path, meta)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("json")
  p.add_argument("-o", "--out", default=None, help="PNG path [default: the JSON's path with _peers.png]")
  a = p.parse_args(argv)
  result = load(a.json)
  out = a.out or os.path.splitext(a.json)[0] + "_peers.png"
  print(plot(result, out))
  return 0


if __name__ == "__main__":
  sys.exit(main())
