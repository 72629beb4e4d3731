"""The compact log of benchmarks/gpu/train_and_eval.sh: each job's console summary and its evals.

  python benchmarks/gpu/summarize_runs.py RUNS_DIR
"""
import json
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks.jsonl import open_jsonl  # noqa: E402
from benchmarks.ship_policy import matrix_summary  # noqa: E402


def matrix_line(name, m):
  cells, sr, worst = matrix_summary(m)
  sp = [c["mean_speed_mps"] for c in cells.values()] + [m["healthy"]["mean_speed_mps"]]
  return (f"{name}: mean success {sum(sr) / len(sr):.3f}, min {min(sr):.3f} ({worst}), FR_knee:free "
          f"{cells['FR_knee:free']['success_rate']:.3f}, healthy {m['healthy']['success_rate']:.3f}, "
          f"speed min {min(sp):.3f} max {max(sp):.3f} m/s, episodes {m['episodes']}, onset {m['onset_s']}")


def averaging_line(path):
  """Policy averaging (--actor-avg): per learner, evals >= 95 % and the best worst-case success of
  the evaluated (averaged) policy and of the online actor, from the same evals."""
  try:
    f = open_jsonl(path)  # or path + ".gz"
  except FileNotFoundError:
    return None
  with f:
    evals = [r for r in map(json.loads, f) if r.get("eval") and "online_learners" in r]
  if not evals:
    return None
  out = []
  for i in range(len(evals[0]["learners"])):
    avg = [r["learners"][i]["min_success"] for r in evals]
    onl = [r["online_learners"][i]["min_success"] for r in evals]
    out.append(f"learner {i}: averaged >=95 % in {sum(a >= 0.95 for a in avg)}/{len(avg)} evals (best {max(avg):.2f}), "
               f"online {sum(o >= 0.95 for o in onl)}/{len(onl)} (best {max(onl):.2f})")
  return "policy averaging: " + "; ".join(out)


def main(root):
  # every job's log, whatever its letter (train_and_eval.sh names them <X>.log; F: the SOLO run)
  for x in sorted(f[:-4] for f in os.listdir(root) if re.fullmatch(r"[A-Z]\.log", f)):
    log = os.path.join(root, f"{x}.log")
    print(f"=== {x}")
    with open(log) as f:
      lines = f.read().splitlines()
    print("\n".join([ln for ln in lines if not ln.startswith("[")][-24:]))
    print("\n".join([ln for ln in lines if "gait eval" in ln][-2:]))
    avg = averaging_line(os.path.join(root, x, "metrics.jsonl"))
    if avg:
      print(avg)
    for name in ("seed-sim", "seed-onset"):
      p = os.path.join(root, x, "eval", name, "metrics.json")
      if os.path.exists(p):
        with open(p) as f:
          m = json.load(f)
        print(name, "faulty", {k: m["faulty"].get(k) for k in ("fell", "mean_speed_mps", "max_dx_mm", "max_dy_mm")},
              "healthy", {k: m["healthy"].get(k) for k in ("fell", "mean_speed_mps")})
    for name in ("matrix", "matrix_native"):
      p = os.path.join(root, x, "eval", name, "matrix.json")
      if os.path.exists(p):
        with open(p) as f:
          print(matrix_line(name, json.load(f)))
    p = os.path.join(root, x, "eval", "double", "double.json")
    if os.path.exists(p):
      with open(p) as f:
        d = json.load(f)
      print(f"double: success {d['success_rate']:.3f} over 216 pairs x {d['episodes']}; per class "
            + ", ".join(f"{k} {c['success_rate']:.2f}" for k, c in d["classes"].items()))


if __name__ == "__main__":
  main(sys.argv[1])
