"""benchmarks/plot_eval_curves.py: per-class gait-eval success curves from a hand-written metrics.jsonl."""
from __future__ import annotations

import json

from benchmarks import plot_eval_curves as curves


def _eval(wall, rear_ff, single):
  """A gait-eval record of two learners: rear free+free at rear_ff (learner 1 20 points lower)."""
  def learner(x):
    return {"min_success": 0.0, "mean_success": 0.9, "single/mean_success": single, "double/mean_success": 0.8,
            "double/rear:free+free/success": x, "double/front:locked+locked/success": 1.0}
  return {"eval": True, "wall_s": wall, "env_steps": int(wall * 1000), "cases": ["none"],
          "learners": [learner(rear_ff), learner(rear_ff - 0.2)]}


def test_curves_png_and_table_from_a_tiny_run(tmp_path, capsys):
  rows = [{"wall_s": 5.0, "recent_return": [1.0, 2.0]}, _eval(10.0, 0.6, 0.9), _eval(20.0, 1.0, 1.0),
          {"wall_s": 3.0, "recent_return": [1.0, 2.0]}, _eval(8.0, 0.3, 0.95)]  # resumed at 20 s: t = 28 s
  (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows) + "\n")
  assert curves.main([str(tmp_path), "--table", "-"]) == 0
  out = capsys.readouterr().out
  png = tmp_path / "eval_curves.png"
  assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"
  assert out.strip().endswith(f"wrote {png}")
  assert "3 evals 10..28 s" in out
  # rear free+free: medians 50 / 90 / 20 %: best at 20 s, last 20 % (70 points lower)
  rear = next(line for line in out.splitlines() if line.startswith("rear:free+free")).split()
  assert rear[1:] == ["90%", "20", "20%", "-70", "100->30", "80->10"]
  assert next(line for line in out.splitlines() if line.startswith("single/mean_success")).split()[1] == "100%"
  for panels in ("learners", "median"):
    p = tmp_path / f"{panels}.png"
    assert curves.main([str(tmp_path / "metrics.jsonl"), "-o", str(p), "--panels", panels]) == 0
    assert p.stat().st_size > 1000


def test_a_missing_or_corrupt_file_is_one_line_and_exit_2(tmp_path, capsys):
  assert curves.main([str(tmp_path / "nope.jsonl")]) == 2
  err = capsys.readouterr().err
  assert err.startswith("plot_eval_curves: cannot read ") and "nope.jsonl" in err and err.count("\n") == 1
  bad = tmp_path / "bad.jsonl"
  bad.write_text(json.dumps(_eval(10.0, 0.5, 0.9)) + "\n{\"wall_s\": 12.0, \"eval\": tr\n")
  assert curves.main([str(bad)]) == 2
  err = capsys.readouterr().err
  assert err.startswith(f"plot_eval_curves: {bad} line 2 is not a metrics record") and err.count("\n") == 1
  no_evals = tmp_path / "train_only.jsonl"
  no_evals.write_text(json.dumps({"wall_s": 1.0, "recent_return": [0.0]}) + "\n")
  assert curves.main([str(no_evals), "-o", str(tmp_path / "x.png")]) == 2
  assert "has no gait evals" in capsys.readouterr().err and not (tmp_path / "x.png").exists()


def test_a_gzipped_log_reads_as_the_plain_one_and_a_missing_one_names_its_path(tmp_path, capsys):
  """docs/results keeps metrics.jsonl gzipped: the .gz named, or found in place of a missing
  metrics.jsonl (a run directory holding only metrics.jsonl.gz), gives the same evals and table."""
  import gzip
  import os
  rows = [{"wall_s": 5.0, "recent_return": [1.0, 2.0]}, _eval(10.0, 0.6, 0.9), _eval(20.0, 1.0, 1.0)]
  text = "".join(json.dumps(r) + "\n" for r in rows)
  plain, packed = tmp_path / "plain", tmp_path / "packed"
  plain.mkdir()
  packed.mkdir()
  (plain / "metrics.jsonl").write_text(text)
  with gzip.open(packed / "metrics.jsonl.gz", "wt") as f:
    f.write(text)
  want = curves.load(str(plain / "metrics.jsonl"))
  assert len(want) == 2
  for path in (packed, packed / "metrics.jsonl", packed / "metrics.jsonl.gz"):
    assert curves.load(str(path)) == want
  assert curves.table(curves.load(str(packed))) == curves.table(want)
  assert curves.main([str(packed), "--table", "-"]) == 0 and (packed / "eval_curves.png").exists()
  capsys.readouterr()
  empty = tmp_path / "empty"
  empty.mkdir()
  assert curves.main([str(empty)]) == 2
  err = capsys.readouterr().err
  assert err.startswith("plot_eval_curves: cannot read ") and os.path.join(str(empty), "metrics.jsonl") in err
  assert err.count("\n") == 1
  (empty / "metrics.jsonl.gz").write_bytes(b"not gzip")  # a broken .gz is one line too
  assert curves.main([str(empty)]) == 2
  err = capsys.readouterr().err
  assert err.startswith("plot_eval_curves: cannot read ") and "metrics.jsonl.gz" in err and err.count("\n") == 1
