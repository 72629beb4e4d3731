"""The benchmark table and JSON encoding: what benchmarks/run.py prints and saves of a row.

`row_line(row)` is one row's line of the table under `HEADER` (printed as each row finishes and
again, sorted, at the end; benchmarks/merge_peers.py prints its merged peer rows with it);
`json_default` is the `json.dump` default for the values a row holds (numpy scalars and arrays, tuples).
"""
from __future__ import annotations

import math


def _fmt(v, spec=",.0f"):
  if v is None or (isinstance(v, float) and not math.isfinite(v)):
    return "-"
  return format(v, spec)


def row_line(r) -> str:
  name = r["row"]
  if name == "profile":
    name = f"profile:{r['piece']}"
  elif name in ("training", "training_utd"):
    name = f"training G={r['updates_per_iter']}"
  elif name == "peer":
    name = f"peer:{r['method']}"
  elif name == "cpu_native":
    name = f"cpu_native T={r['threads']}"
  rate = r.get("env_steps_per_s")
  extra = ""
  if "updates_per_s" in r:
    extra = f"{_fmt(r['updates_per_s'])} upd/s"
  if r["row"] == "profile":
    extra = f"{1e3 * r['iter_s']:.3f} ms/iter ({100 * r['share_of_iteration']:.0f}%)"
  if r["row"] == "memory":
    extra = (f"state {_fmt(r['state_mib'], ',.1f')} MiB, peak {_fmt(r.get('device_peak_in_use_mib'), ',.1f')} MiB")
  if r["row"] == "peer":
    extra = (f"best {_fmt(r['best_return'], '.2f')} | to common {_fmt(r.get('time_to_common_s'), '.1f')}s"
             f" / {_fmt(r.get('env_steps_to_common'), ',')} env steps"
             f" | to target {_fmt(r.get('time_to_target_s'), '.1f')}s / {_fmt(r.get('env_steps_to_target'), ',')}"
             f" | gait best {_fmt(r.get('best_gait_success'), '.0%')}, to {_fmt(r.get('gait_success_level'), '.0%')} "
             f"{_fmt(r.get('time_to_gait_s'), '.1f')}s / {_fmt(r.get('env_steps_to_gait'), ',')}")
  if r["row"] == "gait":
    extra = (f"target {_fmt(r['target_return'], 'g')} at {_fmt(r['time_to_target_s'], '.1f')}s | best "
             f"{_fmt(r['best_recent_return'], '.2f')} | first log {_fmt(r['first_log_s'], '.1f')}s")
  comp = r.get("compile_s")
  call = r.get("call_s")
  return (f"{name:22s} {r.get('num_envs', ''):>6} {_fmt(rate):>14} {_fmt(comp, '.1f'):>8} "
          f"{_fmt(None if call is None else 1e3 * call, '.3f'):>10}  {extra}")


HEADER = f"{'row':22s} {'N':>6} {'env-steps/s':>14} {'compile':>8} {'ms/call':>10}  notes"


def json_default(x):
  try:
    import numpy as np
    if isinstance(x, np.generic):
      return x.item()
    if isinstance(x, np.ndarray):
      return x.tolist()
  except ImportError:
    pass
  if isinstance(x, tuple):
    return list(x)
  return str(x)
