"""Ship one learner of a training run as `policies/<name>/`: policy files, evals, logs, curve, README.

    python benchmarks/ship_policy.py --run RUN_DIR --dest policies/fr_knee_free \
        --title "right-front knee free-swinging" --command "python train.py --num-envs 2048 ..." \
        --device "one NVIDIA H100 80GB HBM3"

Takes RUN_DIR/policy (the run's best learner; `--member i`: RUN_DIR/members/m<i>/policy), the eval
directories RUN_DIR/eval/<name>/ (for a member: RUN_DIR/members/m<i>/eval/<name>/) written by eval.py
(metrics.json, matrix.json, double.json, robustness.json, PNGs), the run's
metrics.jsonl / sweep.json / train log (RUN_DIR.log beside the run, else RUN_DIR/train.log), draws the
learning curve (and, for a run whose gait evals carry double-fault pair classes, the per-class
success curves of benchmarks/plot_eval_curves.py), a heat map of each double.json, and writes a
README whose tables are read from those files (nothing is typed in by hand but the title, command,
device and notes). `--evals A,B` ships only those eval directories; `--spread A,B` adds a table of
the median [min, max] over the run's members of each named eval (RUN_DIR/members/m*/eval/<name>/,
matrix.json or double.json in every member), shipped or not. PNGs are written in 256 colours.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from typing import Any, Dict, List

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

POLICY_FILES = ("policy.json", "actor.npz", "actor.onnx")


def _load(path: str):
  with open(path) as f:
    return json.load(f)


def scenario_rows(evals: Dict[str, Dict[str, Any]]) -> List[str]:
  rows = ["| scenario | robot | fell | mean speed m/s | distance m | lateral drift mm | max \\|dx\\| mm | max \\|dy\\| mm |",
          "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |"]
  for name, m in evals.items():
    for who in ("faulty", "healthy"):
      r = m[who]
      dx = "-" if who == "healthy" else f"{r['max_dx_mm']:.0f}"
      dy = "-" if who == "healthy" else f"{r['max_dy_mm']:.0f}"
      fell = "no" if not r["fell"] else f"at {r['time_to_fall_s']:.2f} s"
      rows.append(f"| {name} ({m['fault']}) | {who} | {fell} | {r['mean_speed_mps']:.3f} | {r['distance_m']:.2f} | "
                  f"{r['lateral_drift_mm']:.0f} | {dx} | {dy} |")
  return rows


def matrix_summary(m: Dict[str, Any]):
  """(cells {'joint:kind': cell}, success rates of the 24 cells + healthy, the worst cell's name)
  of an eval.py matrix.json."""
  cells = {f"{j}:{k}": c for j, d in m["matrix"].items() for k, c in d.items()}
  sr = [c["success_rate"] for c in cells.values()] + [m["healthy"]["success_rate"]]
  return cells, sr, min(cells, key=lambda c: cells[c]["success_rate"])


def matrix_rows(m: Dict[str, Any]) -> List[str]:
  cells, sr, worst = matrix_summary(m)
  out = [f"{m['episodes']} starts per condition, onset {m['onset_s']} s, backend {m['backend']}: mean success "
         f"{sum(sr) / len(sr):.1%}, worst {cells[worst]['success_rate']:.1%} ({worst}), healthy "
         f"{m['healthy']['success_rate']:.1%} at {m['healthy']['mean_speed_mps']:.3f} m/s.", "",
         "| joint | free: success | free: speed m/s | locked: success | locked: speed m/s |",
         "| --- | ---: | ---: | ---: | ---: |"]
  for j, d in m["matrix"].items():
    out.append(f"| {j} | {d['free']['success_rate']:.0%} | {d['free']['mean_speed_mps']:.3f} | "
               f"{d['locked']['success_rate']:.0%} | {d['locked']['mean_speed_mps']:.3f} |")
  return out


def double_rows(d: Dict[str, Any]) -> List[str]:
  """The pair-class table of an eval.py double.json: success (and the worst pair's) per class."""
  from mjx_quad.evaluate.pairs import KIND_PAIRS, RELATIONS
  out = [f"216 double faults (two joints on different legs) x {d['episodes']} starts, onset {d['onset_s']} s, "
         f"backend {d['backend']}: success {d['success_rate']:.1%} over all pairs; per pair class (worst pair):", "",
         "| legs | " + " | ".join(KIND_PAIRS) + " |", "| --- |" + " ---: |" * len(KIND_PAIRS)]
  for r in RELATIONS:
    cells = [d["classes"][f"{r}:{k}"] for k in KIND_PAIRS]
    out.append(f"| {r} | " + " | ".join(f"{c['success_rate']:.0%} ({c['worst_success_rate']:.0%})" for c in cells) + " |")
  return out


def robustness_rows(m: Dict[str, Any]) -> List[str]:
  """The variant table of an eval.py robustness.json: no-fall rate overall and per case (one column
  each for up to 5 cases, else the worst case), healthy speed."""
  cases = m["cases"]
  wide = len(cases) <= 5
  head = f"{len(cases)} cases x {m['episodes']} starts per variant, {m['duration_s']:g} s, backend {m['backend']}"
  if wide:
    out = [f"{head}, mid-gait onset {m['mid_onset_s'][0]:g}..{m['mid_onset_s'][1]:g} s "
           "(definitions: `python eval.py --help`, docs/robustness.md):", "",
           "| variant | no fall | " + " | ".join(f"`{c}`" for c in cases) + " | healthy speed m/s |",
           "| --- | ---: |" + " ---: |" * len(cases) + " ---: |"]
  else:
    out = [f"{head}:", "", "| variant | no fall | worst case | healthy speed m/s |", "| --- | ---: | --- | ---: |"]
  for name, r in m["variants"].items():
    mid = (" | ".join(f"{r['cases'][c]['no_fall']:.0%}" for c in cases) if wide
           else f"{r['worst_case']} {r['worst_no_fall']:.0%}")
    out.append(f"| {name} | {r['overall_no_fall']:.0%} | {mid} | {r['healthy_speed_mps']:.3f} |")
  return out


def _members(run: str) -> List[int]:
  d = os.path.join(run, "members")
  return sorted(int(n[1:]) for n in os.listdir(d) if n[:1] == "m" and n[1:].isdigit()) if os.path.isdir(d) else []


def _spread(vals: List[float]) -> str:
  """'median [min, max]' of rates, in percent."""
  import numpy as np
  v = 100.0 * np.asarray(vals, float)
  return f"{np.median(v):.1f} [{v.min():.1f}, {v.max():.1f}]"


def spread_rows(run: str, names: List[str]) -> List[str]:
  """Median [min, max] over the run's members of each named eval (its matrix.json or double.json in
  RUN/members/m<i>/eval/<name>/ of every member): a double.json's success over all pairs and per
  pair class, a matrix.json's mean over its 25 conditions and its worst cell; the members' own
  values beside. A name missing from a member raises ValueError naming it."""
  from mjx_quad.evaluate.pairs import KIND_PAIRS, RELATIONS
  members = _members(run)
  if not members:
    raise ValueError(f"--spread: {run} has no members/m<i>/")
  found: Dict[str, Dict[int, Dict[str, Any]]] = {}
  for name in names:
    for i in members:
      d = os.path.join(run, "members", f"m{i}", "eval", name)
      f = next((os.path.join(d, f) for f in ("double.json", "matrix.json") if os.path.exists(os.path.join(d, f))), None)
      if f is None:
        raise ValueError(f"--spread {name}: no matrix.json or double.json in {d}")
      found.setdefault(name, {})[i] = dict(_load(f), _file=os.path.basename(f))
  doubles = [n for n in names if all(m["_file"] == "double.json" for m in found[n].values())]
  matrices = [n for n in names if all(m["_file"] == "matrix.json" for m in found[n].values())]
  who = ", ".join(f"m{i}" for i in members)
  out = []
  if doubles:
    first = found[doubles[0]][members[0]]
    out += [f"Double faults, {first['episodes']} starts per pair, onset {first['onset_s']} s: median [min, max] over "
            f"the {len(members)} members (seeds; their own values {who}).", "",
            "| | " + " | ".join(f"`{n}` ({found[n][members[0]]['backend']})" for n in doubles) + " |",
            "| --- |" + " ---: |" * len(doubles)]
    def own(n, get):
      return " / ".join(f"{100 * get(found[n][i]):.1f}" for i in members)
    out.append("| all 216 pairs | " + " | ".join(
        f"{_spread([m['success_rate'] for m in found[n].values()])} ({own(n, lambda m: m['success_rate'])})"
        for n in doubles) + " |")
    for r in RELATIONS:
      for k in KIND_PAIRS:
        c = f"{r}:{k}"
        out.append(f"| {r} {k} | " + " | ".join(
            f"{_spread([m['classes'][c]['success_rate'] for m in found[n].values()])} "
            f"({own(n, lambda m: m['classes'][c]['success_rate'])})" for n in doubles) + " |")
    out.append("")
  if matrices:
    first = found[matrices[0]][members[0]]
    def stat(m, which):
      _, sr, _ = matrix_summary(m)
      return sum(sr) / len(sr) if which == "mean" else min(sr)
    out += [f"Single faults (the 25-condition matrix), {first['episodes']} starts per condition, onset "
            f"{first['onset_s']} s: median [min, max] over the {len(members)} members (their own values {who}).", "",
            "| | " + " | ".join(f"`{n}` ({found[n][members[0]]['backend']})" for n in matrices) + " |",
            "| --- |" + " ---: |" * len(matrices)]
    for which, label in (("mean", "mean over 25 conditions"), ("min", "worst condition")):
      out.append(f"| {label} | " + " | ".join(
          f"{_spread([stat(found[n][i], which) for i in members])} "
          f"({' / '.join(f'{100 * stat(found[n][i], which):.1f}' for i in members)})" for n in matrices) + " |")
    out.append("")
  return out


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--run", required=True)
  p.add_argument("--member", type=int, default=None)
  p.add_argument("--dest", required=True)
  p.add_argument("--title", required=True)
  p.add_argument("--command", required=True)
  p.add_argument("--device", required=True)
  p.add_argument("--notes", default="", help="a paragraph of context (markdown)")
  p.add_argument("--evals", default=None, help="comma-separated eval directories to ship [default: all]")
  p.add_argument("--spread", default=None,
                 help="comma-separated eval names: median [min, max] over the run's members (members/m*/eval/<name>)")
  a = p.parse_args(argv)
  src = os.path.join(a.run, "policy") if a.member is None else os.path.join(a.run, "members", f"m{a.member}", "policy")
  if not os.path.isfile(os.path.join(src, "policy.json")):
    print(f"error: no exported policy in {src}", file=sys.stderr)
    return 2
  try:
    spread = spread_rows(a.run, a.spread.split(",")) if a.spread else []
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  os.makedirs(a.dest, exist_ok=True)
  for f in POLICY_FILES:
    if os.path.exists(os.path.join(src, f)):
      shutil.copy2(os.path.join(src, f), os.path.join(a.dest, f))
  meta = _load(os.path.join(src, "policy.json"))
  logs = os.path.join(a.dest, "logs")
  os.makedirs(logs, exist_ok=True)
  for f in ("metrics.jsonl", "sweep.json", "result.json", "config.json", "final_eval.json"):
    if os.path.exists(os.path.join(a.run, f)):
      shutil.copy2(os.path.join(a.run, f), os.path.join(logs, f))
  log = os.path.join(os.path.dirname(os.path.abspath(a.run)), os.path.basename(os.path.normpath(a.run)) + ".log")
  if not os.path.exists(log):
    log = os.path.join(a.run, "train.log")
  if os.path.exists(log):
    shutil.copy2(log, os.path.join(logs, "train.log"))
  evals: Dict[str, Dict[str, Any]] = {}
  matrices: Dict[str, Dict[str, Any]] = {}
  doubles: Dict[str, Dict[str, Any]] = {}
  robust: Dict[str, Dict[str, Any]] = {}
  # evals of THIS policy: RUN/eval holds those of RUN/policy (the best learner), a member's own
  # evals live in RUN/members/m<i>/eval
  edir = os.path.join(a.run, "eval") if a.member is None else os.path.join(a.run, "members", f"m{a.member}", "eval")
  keep = set(a.evals.split(",")) if a.evals else None
  for name in sorted(os.listdir(edir)) if os.path.isdir(edir) else []:
    if keep is not None and name not in keep:
      continue
    d = os.path.join(edir, name)
    os.makedirs(os.path.join(a.dest, "eval", name), exist_ok=True)
    for f in os.listdir(d):
      if f.endswith((".json", ".png", ".txt")):
        shutil.copy2(os.path.join(d, f), os.path.join(a.dest, "eval", name, f))
    if os.path.exists(os.path.join(d, "metrics.json")):
      evals[name] = _load(os.path.join(d, "metrics.json"))
    if os.path.exists(os.path.join(d, "matrix.json")):
      matrices[name] = _load(os.path.join(d, "matrix.json"))
    if os.path.exists(os.path.join(d, "double.json")):
      doubles[name] = _load(os.path.join(d, "double.json"))
      if "pairs" in doubles[name] and not os.path.exists(os.path.join(d, "double.png")):  # drawn here, anew
        from mjx_quad.evaluate import plots
        plots.double_heatmap(os.path.join(a.dest, "eval", name, "double.png"), doubles[name])
    if os.path.exists(os.path.join(d, "robustness.json")):
      robust[name] = _load(os.path.join(d, "robustness.json"))
  curve = None
  if os.path.exists(os.path.join(a.run, "metrics.jsonl")):
    from benchmarks import learning_curve
    curve = "learning_curve.png"
    learning_curve.main([os.path.join(a.run, "metrics.jsonl"), "--out", os.path.join(a.dest, curve),
                         "--json", os.path.join(a.dest, "learning_curve.json"), "--title", a.title])
  class_curves = None
  if curve:
    from benchmarks import plot_eval_curves
    try:
      evals_run = plot_eval_curves.load(a.run)
      if any(k.startswith("double/") and k.endswith(":free+free/success") for k in evals_run[0]["learners"][0]):
        class_curves = "eval_curves.png"
        plot_eval_curves.plot(evals_run, os.path.join(a.dest, class_curves), title=f"{a.title}: gait eval per pair class")
        class_table = plot_eval_curves.table(evals_run)
    except plot_eval_curves.CurveError:
      pass
  from benchmarks.plot import palette_png
  for root, _, files in os.walk(a.dest):
    for f in files:
      if f.endswith(".png"):
        palette_png(os.path.join(root, f))
  sweep = _load(os.path.join(a.run, "sweep.json")) if os.path.exists(os.path.join(a.run, "sweep.json")) else None
  lines = [f"# {os.path.basename(os.path.normpath(a.dest))}: {a.title}", "",
           "Exported TD3 actor (`actor.npz`, `actor.onnx`, `policy.json`: format in `mjx_quad/deploy/export.py`); "
           f"trained fault spec `{meta.get('fault')}`, observation {meta['observation'].get('size', '?')} numbers"
           f"{' with fault flags' if meta['env_config'].get('observe_fault') else ' without fault flags'}"
           f"{', history ' + str(meta['env_config'].get('history')) if meta['env_config'].get('history') else ''}.",
           "", "## How it was trained", "", f"Device: {a.device}.", "", "```bash", a.command, "```", ""]
  if a.notes:
    lines += [a.notes, ""]
  if sweep:
    i = meta.get("learner", 0) if a.member is None else a.member
    L = sweep["learners"][i] if i is not None and i < len(sweep["learners"]) else None
    lines.append(f"Run: stopped after {sweep['wall_s']:.0f} s ({sweep['stop_reason']}), start-up and compile included.")
    if L and L.get("best"):
      tg = L.get("time_to_gait_s")
      lines.append(f"This policy is learner {L['learner']} (seed {L['seed']}, {L['config']}): "
                   + (f"reached the gait stop at {tg:.0f} s / {L['env_steps_to_gait']:,d} env steps; "
                      if tg is not None else "did not reach the gait stop; ")
                   + f"its best eval at {L['best']['wall_s']:.0f} s: worst-case success "
                     f"{L['best']['summary']['min_success']:.0%}, mean {L['best']['summary']['mean_success']:.0%}.")
    lines.append("")
  if curve:
    lines += [f"![learning curve]({curve})", ""]
  if class_curves:
    lines += ["Gait eval success per double-fault pair class over training (2 pairs of each class x the eval's "
              "starts; `python benchmarks/plot_eval_curves.py RUN_DIR --table -`):", "",
              f"![per-class curves]({class_curves})", "", "```", class_table, "```", ""]
  lines += ["## How it does", "", "`python eval.py --policy DIR ...`, deterministic policy, 10 s (JSON and plots in `eval/`).", ""]
  if evals:
    lines += scenario_rows(evals) + [""]
  for name, m in matrices.items():
    lines += [f"### `{name}`", ""] + matrix_rows(m) + [""]
    if os.path.exists(os.path.join(a.dest, "eval", name, "matrix.png")):
      lines += [f"![{name}](eval/{name}/matrix.png)", ""]
  for name, d in doubles.items():
    lines += [f"### `{name}`", ""] + double_rows(d) + [""]
    if os.path.exists(os.path.join(a.dest, "eval", name, "double.png")):
      lines += [f"![{name}](eval/{name}/double.png)", ""]
  if spread:
    lines += ["## Over the run's seeds", ""] + spread
  for name, r in robust.items():
    lines += [f"### `{name}`", ""] + robustness_rows(r) + [""]
    if os.path.exists(os.path.join(a.dest, "eval", name, "robustness.png")):
      lines += [f"![{name}](eval/{name}/robustness.png)", ""]
  with open(os.path.join(a.dest, "README.md"), "w") as f:
    f.write("\n".join(lines))
  print(f"wrote {a.dest}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
