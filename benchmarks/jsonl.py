"""A run's JSON-lines log, plain or gzipped: train.py writes `metrics.jsonl`; docs/results keeps its
runs' logs as `metrics.jsonl.gz` (`gzip -9n`). The readers of benchmarks/ open either through
`open_jsonl`, so a path naming `metrics.jsonl` works on a stored run as on a fresh one, and join a
resumed run's segments end to end with `joined_wall_s`.
"""
import gzip
import os


def open_jsonl(path):
  """`path` opened as text for reading: through gzip when it ends in `.gz`, or when only `path + '.gz'`
  exists; else as a plain file. Neither existing raises FileNotFoundError naming `path`."""
  path = os.fspath(path)
  if not path.endswith(".gz") and not os.path.exists(path) and os.path.exists(path + ".gz"):
    path += ".gz"
  return gzip.open(path, "rt", encoding="utf-8") if path.endswith(".gz") else open(path, encoding="utf-8")


def joined_wall_s(walls):
  """Each record's wall-clock s since the run's first process started, from the records' own
  `wall_s` in log order: a resumed run appends to the same log with its clock restarting at 0, so
  each segment is put after the one before it (start-up and compilation included)."""
  out, offset, last = [], 0.0, 0.0
  for w in walls:
    if w < last:  # a resumed segment starts its clock at 0
      offset += last
    last = w
    out.append(offset + w)
  return out
