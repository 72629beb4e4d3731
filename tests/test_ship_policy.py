"""benchmarks/ship_policy.py: the shipped README's tables are read from the run's files."""
from __future__ import annotations

import json
import os

from benchmarks import ship_policy


def _write(path, obj):
  os.makedirs(os.path.dirname(path), exist_ok=True)
  with open(path, "w") as f:
    json.dump(obj, f)


def _cell(success, speed):
  return {"success_rate": success, "mean_speed_mps": speed}


def test_ship_policy_copies_files_and_reports_the_numbers(tmp_path):
  run = tmp_path / "R" / "U"
  for i in (0, 1):
    _write(str(run / "members" / f"m{i}" / "policy" / "policy.json"),
           {"fault": "random", "observation": {"size": 72}, "env_config": {"observe_fault": True, "history": 0},
            "learner": i})
    (run / "members" / f"m{i}" / "policy" / "actor.npz").write_bytes(b"npz%d" % i)
  joints = ("FR_abd", "FR_knee")
  matrix = {"episodes": 4, "onset_s": [0.0, 5.0], "backend": "mjx", "healthy": _cell(1.0, 0.21),
            "matrix": {j: {"free": _cell(0.75 if j == "FR_knee" else 1.0, 0.18), "locked": _cell(1.0, 0.2)}
                       for j in joints}}
  _write(str(run / "members" / "m1" / "eval" / "matrix" / "matrix.json"), matrix)
  _write(str(run / "eval" / "matrix" / "matrix.json"), dict(matrix, episodes=99))  # the best learner's
  classes = {f"{r}:{k}": {"success_rate": 1.0, "worst_success_rate": 1.0}
             for r in ("front", "rear", "side", "diagonal") for k in ("free+free", "free+locked", "locked+locked")}
  classes["side:free+free"] = {"success_rate": 0.25, "worst_success_rate": 0.0}
  _write(str(run / "members" / "m1" / "eval" / "double" / "double.json"),
         {"episodes": 2, "onset_s": [0.0, 5.0], "backend": "mjx", "success_rate": 0.9375, "classes": classes})
  _write(str(run / "sweep.json"), {"wall_s": 312.4, "stop_reason": "max time 300s reached", "learners": [
      {"learner": 0, "seed": 0, "config": "(defaults)", "time_to_gait_s": None, "env_steps_to_gait": None,
       "best": {"wall_s": 250.0, "summary": {"min_success": 0.5, "mean_success": 0.9}}},
      {"learner": 1, "seed": 1, "config": "(defaults)", "time_to_gait_s": 240.0, "env_steps_to_gait": 4_000_000,
       "best": {"wall_s": 260.0, "summary": {"min_success": 1.0, "mean_success": 1.0}}}]})
  dest = tmp_path / "policies" / "u"
  rc = ship_policy.main(["--run", str(run), "--member", "1", "--dest", str(dest), "--title", "all faults",
                         "--command", "python train.py --fault random", "--device", "one test GPU"])
  assert rc == 0
  assert (dest / "actor.npz").read_bytes() == b"npz1"  # member 1's files, not member 0's
  assert (dest / "eval" / "matrix" / "matrix.json").exists() and (dest / "logs" / "sweep.json").exists()
  text = (dest / "README.md").read_text()
  assert "one test GPU" in text and "python train.py --fault random" in text
  assert "learner 1 (seed 1" in text and "reached the gait stop at 240 s / 4,000,000 env steps" in text
  # mean success over the 4 cells + healthy: (1 + 1 + 0.75 + 1 + 1) / 5 = 95 %; worst FR_knee:free 75 %
  assert "mean success 95.0%, worst 75.0% (FR_knee:free), healthy 100.0% at 0.210 m/s" in text
  assert "| FR_knee | 75% | 0.180 | 100% | 0.200 |" in text and "99 starts" not in text
  assert "x 2 starts" in text and "success 93.8% over all pairs" in text
  assert "| side | 25% (0%) | 100% (100%) | 100% (100%) |" in text and "| front | 100% (100%) |" in text
  assert ship_policy.main(["--run", str(tmp_path / "nope"), "--dest", str(dest), "--title", "t",
                           "--command", "c", "--device", "d"]) == 2


def _double(success, side_ff, backend):
  """A double.json: every class at `success` but side free+free, one pair per class in `pairs`."""
  classes = {f"{r}:{k}": {"success_rate": success, "worst_success_rate": 0.5}
             for r in ("front", "rear", "side", "diagonal") for k in ("free+free", "free+locked", "locked+locked")}
  classes["side:free+free"] = {"success_rate": side_ff, "worst_success_rate": 0.0}
  return {"episodes": 4, "onset_s": [0.0, 5.0], "backend": backend, "duration_s": 10.0, "success_rate": success,
          "healthy": _cell(1.0, 0.2), "classes": classes,
          "pairs": {"FR_knee:free,FL_knee:free": {"success_rate": 0.25}, "FR_hip:locked,RL_abd:free": {"success_rate": 1.0}}}


def test_ship_policy_spread_over_members_heat_map_and_class_curves(tmp_path):
  run = tmp_path / "R"
  matrix = lambda worst: {"episodes": 32, "onset_s": [0.0, 5.0], "backend": "mujoco", "healthy": _cell(1.0, 0.2),
                          "matrix": {"FR_knee": {"free": _cell(worst, 0.18), "locked": _cell(1.0, 0.2)}}}
  for i, (succ, side) in enumerate(((0.9, 0.5), (0.8, 0.25), (0.85, 0.75))):
    _write(str(run / "members" / f"m{i}" / "policy" / "policy.json"),
           {"fault": "random", "observation": {"size": 60}, "env_config": {"observe_fault": False}, "learner": i})
    _write(str(run / "members" / f"m{i}" / "eval" / "double-native" / "double.json"), _double(succ, side, "mujoco"))
    _write(str(run / "members" / f"m{i}" / "eval" / "matrix-native" / "matrix.json"), matrix(0.25 * (i + 2)))
  _write(str(run / "members" / "m0" / "eval" / "not-shipped" / "matrix.json"), matrix(1.0))
  learner = lambda x: {"min_success": 0.0, "mean_success": 0.9, "single/mean_success": 1.0, "double/mean_success": x,
                       "double/side:free+free/success": x}
  rows = [{"wall_s": 5.0, "env_steps": 10, "recent_return": [1.0, 2.0, 3.0], "fall_rate": [0.0] * 3, "speed": [0.2] * 3,
           "env_steps_per_s": 2.0},
          {"eval": True, "wall_s": 10.0, "env_steps": 20, "cases": ["none"], "learners": [learner(0.5)] * 3}]
  (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
  (run / "train.log").write_text("the run's log\n")
  dest = tmp_path / "policies" / "d"
  args = ["--run", str(run), "--member", "0", "--dest", str(dest), "--title", "two joints", "--command", "c",
          "--device", "d", "--evals", "double-native,matrix-native"]
  assert ship_policy.main(args + ["--spread", "double-native,matrix-native"]) == 0
  text = (dest / "README.md").read_text()
  # over all pairs 90 / 80 / 85 % -> median 85 [80, 90]; side free+free 50 / 25 / 75 -> 50 [25, 75]
  assert "| all 216 pairs | 85.0 [80.0, 90.0] (90.0 / 80.0 / 85.0) |" in text
  assert "| side free+free | 50.0 [25.0, 75.0] (50.0 / 25.0 / 75.0) |" in text
  # matrix (FR_knee free, locked, healthy): means (0.5 + 2) / 3, (0.75 + 2) / 3, 1; worst 50 / 75 / 100
  assert "| mean over 25 conditions | 91.7 [83.3, 100.0] (83.3 / 91.7 / 100.0) |" in text
  assert "| worst condition | 75.0 [50.0, 100.0] (50.0 / 75.0 / 100.0) |" in text
  assert "not-shipped" not in text and not (dest / "eval" / "not-shipped").exists()
  png = dest / "eval" / "double-native" / "double.png"
  assert png.stat().st_size > 1000 and "![double-native](eval/double-native/double.png)" in text
  assert (dest / "eval_curves.png").stat().st_size > 1000 and "![per-class curves](eval_curves.png)" in text
  assert (dest / "logs" / "train.log").read_text() == "the run's log\n"  # RUN/train.log when no RUN.log
  from PIL import Image
  assert Image.open(png).mode == "P"  # shipped in 256 colours
  assert ship_policy.main(args + ["--spread", "double-mjx"]) == 2  # a name some member lacks


def test_learning_curve_of_a_population_has_one_line_per_learner(tmp_path, monkeypatch):
  from benchmarks import learning_curve
  rows = [{"wall_s": 10.0 * k, "env_steps": 1000 * k, "recent_return": [-5.0 + k, -6.0 + k],
           "fall_rate": [0.01, 0.02], "speed": [0.1, 0.2]} for k in range(1, 4)]
  rows.append({"eval": True, "wall_s": 30.0, "env_steps": 3000, "cases": ["FR_knee:free", "none"],
               "learners": [{"min_success": 0.5}, {"min_success": 1.0}]})
  path = tmp_path / "metrics.jsonl"
  path.write_text("\n".join(json.dumps(r) for r in rows))
  lines = []
  import matplotlib.axes
  orig = matplotlib.axes.Axes.plot
  monkeypatch.setattr(matplotlib.axes.Axes, "plot", lambda self, x, y, *a, **k: lines.append(
      (list(x), list(y), k.get("label"))) or orig(self, x, y, *a, **k))
  learning_curve.main([str(path), "--out", str(tmp_path / "c.png")])
  falls = [y for _, y, lab in lines if lab and lab.startswith("falls")]
  assert falls == [[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]  # per learner, in percent (not a list repeated)
  assert [lab for *_, lab in lines if lab and "worst case" in lab] == ["learner 0: worst case", "learner 1: worst case"]
  assert (tmp_path / "c.png").stat().st_size > 1000
  assert not [lab for *_, lab in lines if lab and "|dx|" in lab]  # no COM in these evals: no COM panel
  # evals that carry the COM deviation get a panel of it, per learner and axis, in mm
  rows[-1]["learners"] = [{"min_success": 0.5, "com_dx_mm": 12.0, "com_dy_mm": 4.0},
                          {"min_success": 1.0, "com_dx_mm": 3.0, "com_dy_mm": 7.5}]
  path.write_text("\n".join(json.dumps(r) for r in rows))
  lines.clear()
  learning_curve.main([str(path), "--out", str(tmp_path / "c.png")])
  com = {lab: y for _, y, lab in lines if lab and "|d" in lab}
  assert com == {"learner 0: |dx|": [12.0], "learner 0: |dy|": [4.0], "learner 1: |dx|": [3.0], "learner 1: |dy|": [7.5]}


def test_robustness_rows_read_the_suites_json():
  cell = lambda nf, v: {"no_fall": nf, "mean_speed_mps": v}
  m = {"cases": ["none", "FR_knee:free", "FR_knee:free@1..5"], "episodes": 4, "duration_s": 10.0,
       "backend": "mujoco", "mid_onset_s": [1.0, 5.0],
       "variants": {"nominal": {"overall_no_fall": 1.0, "healthy_speed_mps": 0.175, "worst_case": "none",
                                "worst_no_fall": 1.0, "cases": {"none": cell(1.0, 0.17), "FR_knee:free": cell(1.0, 0.18),
                                                                "FR_knee:free@1..5": cell(1.0, 0.18)}},
                    "motor_x0.6": {"overall_no_fall": 1 / 12, "healthy_speed_mps": 0.131, "worst_case": "FR_knee:free",
                                   "worst_no_fall": 0.0, "cases": {"none": cell(0.25, 0.13), "FR_knee:free": cell(0.0, 0.1),
                                                                   "FR_knee:free@1..5": cell(0.0, 0.1)}}}}
  rows = ship_policy.robustness_rows(m)
  assert rows[0].startswith("3 cases x 4 starts per variant, 10 s, backend mujoco, mid-gait onset 1..5 s")
  assert "| nominal | 100% | 100% | 100% | 100% | 0.175 |" in rows
  assert "| motor_x0.6 | 8% | 25% | 0% | 0% | 0.131 |" in rows
  # 49 cases: one column for the worst case instead of one per case
  many = dict(m, cases=[f"c{i}" for i in range(49)])
  assert "| motor_x0.6 | 8% | FR_knee:free 0% | 0.131 |" in ship_policy.robustness_rows(many)
