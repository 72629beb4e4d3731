"""Per-seed rows and the median [min, max] over seeds of benchmarks/gpu/main_job.sh's runs.

  python benchmarks/gpu/summarize_main.py OUT/main      # reads OUT/main/s<seed>/{result,final_eval}.json

Per seed: why it stopped, its wall-clock, the time and env steps to the gait stop (None: not met),
and the exported policy's seed-sim / seed-onset walk (fell, faulty speed, max |dx| / |dy| in mm).
A population run (EXTRA="--population P" or "--sweep ...": sweep.json) also gets one line per
learner and one per configuration of its ranking (time to gait, median [min, max] over its seeds:
learners that shared one card, which the line says).
"""
import json
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from mjx_quad.train.population import spread  # noqa: E402


def _load(path):
  if not os.path.exists(path):
    return None
  with open(path) as f:
    return json.load(f)


def seed_row(run_dir):
  res = _load(os.path.join(run_dir, "result.json")) or _load(os.path.join(run_dir, "sweep.json"))  # population
  fin = _load(os.path.join(run_dir, "final_eval.json"))
  row = {"stop": res["stop_reason"] if res else "no result.json / sweep.json", "wall_s": res["wall_s"] if res else None,
         "time_to_gait_s": None, "env_steps_to_gait": None}
  if res and res.get("learners"):
    first = res["learners"][res.get("best_learner") or 0]  # a population: its best learner
    row["time_to_gait_s"] = first.get("time_to_gait_s")
    row["env_steps_to_gait"] = first.get("env_steps_to_gait")
  for name in ("seed-sim", "seed-onset"):
    f = (fin or {}).get(name, {}).get("faulty")
    row[name] = None if f is None else {k: f.get(k) for k in ("fell", "mean_speed_mps", "max_dx_mm", "max_dy_mm")}
  return row


def population_lines(run_dir):
  """The learners and the ranking of a population run's sweep.json ([] for a single learner)."""
  res = _load(os.path.join(run_dir, "sweep.json"))
  if not res or len(res.get("learners", ())) < 2:
    return []
  n = len(res["learners"])
  lines = [f"  learner {l['learner']} (seed {l['seed']}, {l['config']}): to gait {l['time_to_gait_s']} s "
           f"({l['env_steps_to_gait']} env steps)" for l in res["learners"]]
  for r in res.get("ranking", ()):
    lines.append(f"  config {r['config']}: time to gait s {_spread_of(r['time_to_gait_s'])} "
                 f"(reached {r['reached']}/{len(r['seeds'])}; {n} learners on one card)")
  return lines


def _spread_of(s):
  return "-" if s["median"] is None else f"{s['median']:.1f} [{s['min']:.1f}, {s['max']:.1f}] over {s['n']}"


def _spread(values):
  """median [min, max] over the seeds that have a value (population.spread, as sweep.json's)."""
  return _spread_of(spread(values))


def main(root):
  seeds = sorted((int(m.group(1)), d) for d in os.listdir(root) if (m := re.fullmatch(r"s(\d+)", d)))
  if not seeds:
    raise SystemExit(f"summarize_main: no s<seed>/ run directories under {root!r}")
  dirs = {s: os.path.join(root, d) for s, d in seeds}
  rows = {s: seed_row(dirs[s]) for s in dirs}
  for s, r in rows.items():
    walk = "; ".join(f"{n} " + ("-" if r[n] is None else
                               f"{'FELL' if r[n]['fell'] else 'up'} {r[n]['mean_speed_mps']:.3f} m/s "
                               f"{r[n]['max_dx_mm']:.0f}/{r[n]['max_dy_mm']:.0f} mm") for n in ("seed-sim", "seed-onset"))
    print(f"seed {s}: {r['stop']}, wall {float('nan') if r['wall_s'] is None else r['wall_s']:.1f} s, to gait {r['time_to_gait_s']} s "
          f"({r['env_steps_to_gait']} env steps); {walk}")
    for line in population_lines(dirs[s]):
      print(line)
  print(f"time to gait s: {_spread([r['time_to_gait_s'] for r in rows.values()])} "
        f"(reached {sum(r['time_to_gait_s'] is not None for r in rows.values())}/{len(rows)})")
  for n in ("seed-sim", "seed-onset"):
    for k in ("max_dx_mm", "max_dy_mm"):
      print(f"{n} {k}: {_spread([r[n][k] if r[n] else None for r in rows.values()])}")
  return rows


if __name__ == "__main__":
  main(sys.argv[1])
