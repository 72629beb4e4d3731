"""Worst-case gait-eval success over env steps, 8 updates of 512 against 16 of 256, seeds 0-5.

  python docs/results/cpu_updates16/plot.py   (writes success.png beside this file)
"""
import gzip
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True, sharey=True)
for s, ax in enumerate(axes.flat):
  for v, color, label in (("base", "tab:gray", "8 x 512 (before)"), ("g16", "tab:blue", "16 x 256 (default)")):
    rows = [json.loads(l) for l in gzip.open(os.path.join(HERE, f"{v}_s{s}", "metrics.jsonl.gz"), "rt")]
    ev = [r for r in rows if r.get("eval")]
    ax.plot([r["env_steps"] / 1e6 for r in ev], [100 * r["learners"][0]["min_success"] for r in ev],
            "o-", color=color, label=label, ms=3)
  ax.set_title(f"seed {s}" + (" (cap 600 s)" if s < 3 else " (cap 1100 s)"))
  ax.grid(alpha=0.3)
for ax in axes[1]:
  ax.set_xlabel("env steps (M)")
for ax in axes[:, 0]:
  ax.set_ylabel("worst-case gait success (%)")
axes[0, 0].legend(loc="upper left", fontsize=8)
fig.suptitle("CPU-sized fast recipe, 2-core CPU, 2026-12-23: gait stop = 2 evals >= 95 % in a row")
fig.tight_layout()
fig.savefig(os.path.join(HERE, "success.png"), dpi=90)
