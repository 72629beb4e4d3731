"""Median and spread over seeds where some seeds never got there (`censored`), and their text (`fmt`).

A seed without a value (None: it never reached the level before its run ended) counts as later than
its run's end, +inf, so the median is a lower bound only where more than half of the seeds lack a
value; `fmt` writes such a value as "> END" (the run's end, in the same unit).
"""
from __future__ import annotations

from typing import Dict, Iterable, Optional

import numpy as np


def censored(values: Iterable[Optional[float]]) -> Dict[str, float]:
  """median / min / max over every seed (None as +inf) and n, how many seeds have a value."""
  a = np.asarray([np.inf if v is None else float(v) for v in values], np.float64)
  if a.size == 0:
    raise ValueError("no seeds to summarise")
  return {"median": float(np.median(a)), "min": float(a.min()), "max": float(a.max()), "n": int(np.isfinite(a).sum())}


def fmt(s: Dict[str, float], scale: float, unit: str, spec: str, end: float) -> str:
  """'median [min, max]' of a `censored` summary, each value times `scale` with `unit`; an infinite
  one as '> END' (`end`, the latest the run saw, in the values' unit before scaling)."""
  def one(v):
    return f"> {end * scale:{spec}}{unit}" if not np.isfinite(v) else f"{v * scale:{spec}}{unit}"
  return f"{one(s['median'])} [{one(s['min'])}, {one(s['max'])}]"
