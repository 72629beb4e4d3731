#!/usr/bin/env python
"""Scaling plot from a benchmarks/run.py JSON: env control steps/s vs robots, log-log.

  python benchmarks/plot.py out/bench.json                 # writes out/bench.png
  python benchmarks/plot.py out/bench.json -o scaling.png

Lines: the MJX ceiling (raw mjx.step), our env, rollout and training (default G) at each
--num-envs; training at the other update ratios, the Brax peers and native MuJoCo on the CPU
as markers at the sizes they were run.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections import defaultdict


def series(rows):
  """{label: [(num_envs, env_steps_per_s), ...]} from the JSON rows."""
  out = defaultdict(list)
  default_g = None
  for r in rows:
    if r["row"] == "training" and default_g is None:
      default_g = r["updates_per_iter"]
  for r in rows:
    rate, n = r.get("env_steps_per_s"), r.get("num_envs")
    if rate is None or n is None or not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
      continue
    name = r["row"]
    if name in ("ceiling", "env", "rollout"):
      label = {"ceiling": "ceiling: raw mjx.step", "env": "ours: env.step", "rollout": "ours: rollout"}[name]
    elif name == "training":
      g = r["updates_per_iter"]
      label = "ours: training (G=%d)" % g if g == default_g else "ours: training G=%d" % g
    elif name == "peer":
      label = {"ours_td3": "peer run: ours TD3", "brax_sac": "Brax SAC", "brax_ppo": "Brax PPO"}.get(
          r["method"], r["method"])
    elif name == "cpu_native":
      label = f"native MuJoCo CPU, {r['threads']} thread{'s' if r['threads'] > 1 else ''}"
    elif name == "cpu_env":
      label = "ours: env.step on CPU"
    else:
      continue
    out[label].append((n, rate))
  return {k: sorted(v) for k, v in out.items()}


def plot(result, path: str) -> str:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  meta = result.get("meta", {})
  s = series(result["rows"])
  fig, ax = plt.subplots(figsize=(8, 5.5))
  def style(label):
    if label == "ceiling: raw mjx.step":
      return dict(color="k", ls="--", marker="o")
    if label == "ours: env.step":
      return dict(color="C0", marker="o")
    if label == "ours: rollout":
      return dict(color="C1", marker="o")
    if label.startswith("ours: training (G="):
      return dict(color="C2", marker="o", lw=2)
    if label.startswith("ours: training G="):
      return dict(color="C2", ls=":", marker="x", ms=8)
    if label == "ours: env.step on CPU":
      return dict(color="C0", ls="none", marker="o", mfc="none", ms=9)
    marker = {"B": "s", "n": "^", "p": "D"}.get(label[0], "x")
    return dict(ls="none", marker=marker, ms=8)

  for label, pts in s.items():
    xs, ys = zip(*pts)
    ax.plot(xs, ys, label=label, **style(label))
  ax.set_xscale("log", base=2)
  ax.set_yscale("log")
  ax.set_xlabel("robots (num_envs)")
  ax.set_ylabel("env control steps / s  (25 ms steps)")
  title = f"mjx_quad throughput on {meta.get('device', '?')}"
  if meta.get("smoke"):
    title += "  [SMOKE: meaningless numbers]"
  ax.set_title(title)
  ax.grid(True, which="both", alpha=0.3)
  ax.legend(fontsize=8, loc="best")
  return save(fig, path, meta)


def save(fig, path: str, meta) -> str:
  """The versions footer, then the PNG (shared by benchmarks/plot_peers.py); closes the figure."""
  import matplotlib.pyplot as plt
  fig.text(0.01, 0.01, f"jax {meta.get('jax')}, mujoco {meta.get('mujoco')}, mjx {meta.get('mujoco_mjx')}, "
           f"brax {meta.get('brax')}, commit {str(meta.get('git_commit'))[:10]}", fontsize=7, alpha=0.7)
  fig.tight_layout(rect=(0, 0.03, 1, 1))
  fig.savefig(path, dpi=120)
  plt.close(fig)
  return path


def palette_png(path: str) -> None:
  """Rewrites a PNG in 256 colours (a third of the size or less, for the PNGs the repository ships),
  where Pillow is installed; one already in a palette is left as it is."""
  try:
    from PIL import Image
  except ImportError:
    return
  with Image.open(path) as im:
    if im.mode == "P":
      return
    small = im.convert("RGB").quantize(256)
  small.save(path, optimize=True)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("json")
  p.add_argument("-o", "--out", default=None, help="PNG path [default: the JSON's path with .png]")
  a = p.parse_args(argv)
  with open(a.json) as f:
    result = json.load(f)
  out = a.out or os.path.splitext(a.json)[0] + ".png"
  print(plot(result, out))
  return 0


if __name__ == "__main__":
  sys.exit(main())
