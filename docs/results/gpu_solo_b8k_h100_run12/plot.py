"""Worst-case gait-eval success over wall-clock, the GPU default (batch 16,384) against batch 8,192,
each run alone on one H100, seeds 0-2 (GPU run 12).

  python docs/results/gpu_solo_b8k_h100_run12/plot.py   (writes success.png beside this file)
"""
import gzip
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharey=True)
for s, ax in enumerate(axes):
  for v, color, label in (("solo", "tab:blue", "batch 16,384 (default)"), ("b8k", "tab:orange", "batch 8,192")):
    rows = [json.loads(l) for l in gzip.open(os.path.join(HERE, v, f"s{s}", "metrics.jsonl.gz"), "rt")]
    ev = [r for r in rows if r.get("eval")]
    ax.plot([r["wall_s"] for r in ev], [100 * r["learners"][0]["min_success"] for r in ev],
            "o-", color=color, label=label, ms=4)
  ax.set_title(f"seed {s}")
  ax.set_xlabel("wall-clock since launch (s)")
  ax.grid(alpha=0.3)
axes[0].set_ylabel("worst-case gait success (%)")
axes[0].legend(loc="lower right", fontsize=8)
fig.suptitle("python train.py alone on an H100, evals every 1.05 M env steps; stop = 2 evals >= 95 % in a row")
fig.tight_layout()
fig.savefig(os.path.join(HERE, "success.png"), dpi=90)
