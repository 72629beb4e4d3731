#!/usr/bin/env python
"""One peers table from several `benchmarks/run.py --suite peers` JSONs of the same machine.

Three methods at >= 180 s each do not fit one 10-minute device call, so the suite runs as
`--peer-methods ours sac` in one call and `--peer-methods ppo` in the next, on the same warm
machine; this joins them and compares them again as one run (the 'common' return level and
every time_to_* recomputed from the stored curves by `peer_curves.compare`):

  python benchmarks/merge_peers.py a.json b.json --json peers.json   # then plot_peers.py peers.json

Refuses runs of different devices, machines (host), sizes (--smoke), options or peer budgets,
one method twice at the same robot count, and a file that is not a run.py JSON (one-line errors).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)


def load_run(path: str) -> dict:
  """A benchmarks/run.py --json file; ValueError naming the file when it can't be read or isn't one."""
  try:
    with open(path) as f:
      run = json.load(f)
  except (OSError, ValueError) as e:  # json.JSONDecodeError is a ValueError
    raise ValueError(f"{path} is not a benchmarks/run.py JSON ({e})") from None
  if not isinstance(run, dict) or "meta" not in run or "rows" not in run:
    raise ValueError(f"{path} is not a benchmarks/run.py JSON (no 'meta' and 'rows')")
  return run


def require_same(runs, fields) -> None:
  """ValueError naming the first meta field of `fields` ((key, what) pairs) on which the run.py JSONs
  `runs` disagree: their times do not compare."""
  for key, what in fields:
    seen = sorted({json.dumps(r["meta"].get(key), sort_keys=True) for r in runs})
    if len(seen) != 1:
      raise ValueError(f"the runs come from different {what} ({', '.join(seen)}): their times do not compare")


def merge_runs(runs):
  """{"meta", "rows", "errors"} of run.py JSONs -> one such dict: the first run's meta with
  `merged_from` (each run's command, start, commit), every non-peer row, the peer rows merged."""
  from benchmarks import peer_curves
  if not runs:
    raise ValueError("no runs to merge")
  require_same(runs, (("device", "devices"), ("host", "machines"), ("smoke", "sizes (--smoke)"),
                      ("options", "env/benchmark options")))
  rows = [row for r in runs for row in r["rows"]]
  peer_rows = [row for row in rows if row["row"] == "peer"]
  if not peer_rows:
    raise ValueError("none of the runs has a peer row")
  meta = dict(runs[0]["meta"], merged_from=[{k: r["meta"].get(k) for k in ("command", "started", "git_commit")}
                                            for r in runs],
              complete=all(r["meta"].get("complete", False) for r in runs))
  return {"meta": meta, "rows": [row for row in rows if row["row"] != "peer"] + peer_curves.merge(peer_rows),
          "errors": [e for r in runs for e in r.get("errors", [])]}


def from_files(p: argparse.ArgumentParser, fn, paths):
  """fn(the run.py JSONs at `paths`); a file that is not one, a refusal (ValueError) or a row without
  a field the peers need ends as a one-line usage error of `p` (exit 2)."""
  try:
    return fn([load_run(path) for path in paths])
  except ValueError as e:
    p.error(str(e))
  except KeyError as e:
    p.error(f"a row lacks the field {e} (not a run.py --suite peers JSON?)")


def write_json(path: str, obj) -> None:
  """`obj` as indented JSON at `path`, atomically (a .tmp beside it, then renamed)."""
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump(obj, f, indent=1)
  os.replace(tmp, path)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("runs", nargs="+", help="run.py --json files")
  p.add_argument("--json", required=True, help="write the merged result here")
  a = p.parse_args(argv)
  merged = from_files(p, merge_runs, a.runs)
  write_json(a.json, merged)
  from benchmarks.report import row_line
  for row in merged["rows"]:
    if row["row"] == "peer":
      print(row_line(row))
  print(f"wrote {a.json}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
