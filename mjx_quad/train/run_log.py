"""A run's records: metrics.jsonl, TensorBoard scalars and the console line.

`RunLog.write(rec)` appends one JSON line (scalars; a population's per-learner
values as lists) and, for scalars and for each learner of a population, TensorBoard
scalars (`m<i>/<key>`). `line(rec)` formats the progress line: for a population,
the median and [min, max] over learners.
"""
from __future__ import annotations

import json
import math
import os
from typing import Any, Dict

import jax
import numpy as np

from mjx_quad.config_json import to_jsonable


def device_memory() -> Dict[str, float]:
  """Peak/current device memory in GiB where the backend reports it (GPU), else nothing."""
  try:
    stats = jax.devices()[0].memory_stats() or {}
  except Exception:  # CPU backends may not implement it
    return {}
  out = {}
  for k in ("peak_bytes_in_use", "bytes_in_use"):
    if k in stats:
      out["mem/" + k.replace("_bytes", "").replace("bytes_", "") + "_gib"] = stats[k] / 2**30
  return out


def host_record(metrics: Dict[str, Any]) -> Dict[str, Any]:
  """Device metrics (fetched) -> JSON-ready floats, or lists of floats per learner."""
  return {k: (float(v) if np.ndim(v) == 0 else np.asarray(v, np.float64).tolist())
          for k, v in metrics.items()}


def _stat(v, fmt: str) -> str:
  if isinstance(v, list):
    a = np.asarray(v, np.float64)
    if not np.isfinite(a).any():
      return "n/a"
    return f"{np.nanmedian(a):{fmt}} [{np.nanmin(a):{fmt}},{np.nanmax(a):{fmt}}]"
  if v is None or (isinstance(v, float) and math.isnan(v)):
    return "n/a"
  return f"{v:{fmt}}"


def line(rec: Dict[str, Any]) -> str:
  terms = " ".join(f"{k[7:]}={_stat(rec[k], '+.4f')}" for k in sorted(rec)
                   if k.startswith("reward/") and k != "reward/total")
  return (f"[{rec['wall_s']:7.1f}s] steps {rec['env_steps']:>11,d} | "
          f"{rec['env_steps_per_s']:>9,.0f} st/s | return(100) {_stat(rec.get('recent_return'), '.2f')} | "
          f"fall {_stat(rec['fall_rate'], '.4f')} | v {_stat(rec['speed'], '+.3f')} | "
          f"closs {_stat(rec.get('td3/critic_loss', 0.0), '.3g')} | {terms}")


def pairs_part(s: Dict[str, Any]) -> str:
  """An eval with double faults (gait.summary's 'double/...' keys): the single and double cases'
  worst success and each pair class's mean, by leg relation (free+free/free+locked/locked+locked);
  '' without them."""
  if "double/mean_success" not in s:
    return ""
  rel: Dict[str, list] = {}
  for k, v in s.items():  # 'double/<relation>:<kinds>/success', in the summary's class order
    if k.startswith("double/") and k.endswith("/success") and ":" in k:
      rel.setdefault(k.split("/")[1].split(":")[0], []).append(f"{v:.0%}"[:-1])
  return (f" | single min {s['single/min_success']:.0%} | pairs min {s['double/min_success']:.0%} mean "
          f"{s['double/mean_success']:.0%} (ff/fl/ll %): " + " ".join(f"{r} {'/'.join(x)}" for r, x in rel.items()))


def eval_line(wall_s: float, summaries, cases) -> str:
  """One line per eval: each learner's worst-case success (and per case for one learner; per pair
  class where the eval has double faults: `pairs_part`)."""
  if len(summaries) == 1:
    s = summaries[0]
    per = " ".join(f"{c}: {s[c + '/success']:.0%} " + (f"v {s[c + '/speed']:+.3f}" if math.isfinite(s[c + '/speed'])
                                                       else "all fell")  # speed counts robots up at 10 s
                   for c in cases if c + "/success" in s)
    com = ""
    if math.isfinite(s.get("com_dx_mm", float("nan"))):
      com = f" | COM vs healthy dx {s['com_dx_mm']:.0f} dy {s['com_dy_mm']:.0f} mm"
    return (f"[{wall_s:7.1f}s] gait eval: success min {s['min_success']:.0%} mean "
            f"{s['mean_success']:.0%} | {per}{com}{pairs_part(s)}")
  mins = " ".join(f"{s['min_success']:.0%}" for s in summaries)
  pairs = ("" if "double/mean_success" not in summaries[0] else
           " | pairs mean per learner: " + " ".join(f"{s['double/mean_success']:.0%}" for s in summaries))
  return f"[{wall_s:7.1f}s] gait eval, worst-case success per learner: {mins}{pairs}"


class RunLog:
  def __init__(self, out_dir: str, enabled: bool = True):
    self.file = open(os.path.join(out_dir, "metrics.jsonl") if enabled else os.devnull, "a")
    self.tb = None
    if enabled:
      try:
        from tensorboardX import SummaryWriter
        self.tb = SummaryWriter(os.path.join(out_dir, "tb"))
      except ImportError:  # optional
        pass

  def write(self, rec: Dict[str, Any]) -> None:
    self.file.write(json.dumps(to_jsonable(rec)) + "\n")
    self.file.flush()
    if self.tb is None:
      return
    step = rec.get("env_steps", 0)
    for k, v in rec.items():
      if isinstance(v, float) and math.isfinite(v):
        self.tb.add_scalar(k, v, step)
      elif isinstance(v, list) and all(isinstance(x, (int, float)) for x in v):
        for i, x in enumerate(v):
          if math.isfinite(x):
            self.tb.add_scalar(f"m{i}/{k}", x, step)

  def close(self) -> None:
    self.file.close()
    if self.tb is not None:
      self.tb.close()
