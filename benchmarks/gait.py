"""Time to gait: wall clock from launching `python train.py ...` to the first log record whose
mean return (last 100 finished episodes) reaches the target, compilation and start-up included.

`train.py` runs as a subprocess with `--max-time BUDGET`; its progress lines are read as they
are printed and stamped with the time since launch, and matched in order with the records of
`OUT/metrics.jsonl` (one progress line per record). The run directory is a temporary one.

Run this BEFORE the calling process touches the GPU: jax preallocates most of the device's
memory in the first process that uses it.
"""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_PROGRESS = re.compile(r"^\[\s*[0-9.]+s\] steps ")
_COMPILE = re.compile(r"init ([0-9.]+)s, first iteration \(compile \+ run\) ([0-9.]+)s")
RECENT = 100  # mjx_quad.train.trainer.RECENT (not imported: keep jax out of this process's start)


def smoke_args() -> List[str]:
  # no final eval: the smoke checks that the row is read off train.py's output, which ends before it
  # (tests/test_final_eval.py covers the final eval)
  return ["--num-envs", "4", "--batch-size", "16", "--buffer-size", "4096", "--warmup-steps", "0",
          "--total-steps", str(4 * 8 * 3), "--log-every", "0", "--episode-steps", "50", "--final-eval", "0"]


def run(num_envs: int, budget_s: float, target: Optional[float] = None,
        extra_args: Sequence[str] = (), smoke: bool = False,
        levels: Sequence[float] = (0.0, 5.0, 10.0, 15.0, 20.0),
        env: Optional[Dict[str, str]] = None, say: Callable[[str], None] = print) -> Dict[str, Any]:
  out_dir = tempfile.mkdtemp(prefix="mjx_quad_gait_")
  # smoke: a step budget of a few iterations ends the run; the clock must not cut it first
  args = [sys.executable, os.path.join(ROOT, "train.py"), "--out", os.path.join(out_dir, "run"),
          "--max-time", str(max(budget_s, 1800.0) if smoke else budget_s)]
  if smoke:
    args += smoke_args()
  else:
    args += ["--num-envs", str(num_envs), "--log-every", "5"]
  if target is not None:
    args += ["--target-return", str(target)]
  args += list(extra_args)
  penv = dict(os.environ if env is None else env)
  penv["PYTHONUNBUFFERED"] = "1"
  penv["PYTHONPATH"] = os.pathsep.join([ROOT] + [p for p in penv.get("PYTHONPATH", "").split(os.pathsep) if p])
  say("  gait: " + " ".join(args[1:]))
  t0 = time.perf_counter()
  proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          bufsize=1, cwd=ROOT, env=penv)
  stamps: List[float] = []
  tail: List[str] = []
  compile_s = init_s = first_line_s = None
  stop_line = None
  for line in proc.stdout:
    now = time.perf_counter() - t0
    line = line.rstrip("\n")
    if "warp" in line.lower():  # MJX's optional-backend import notice
      continue
    tail = (tail + [line])[-40:]
    if first_line_s is None and line.startswith("mjx_quad:"):
      first_line_s = now
    if _PROGRESS.match(line):
      stamps.append(now)
      if smoke or len(stamps) % 6 == 1:
        say(f"    gait t={now:7.1f}s {line[:120]}")
    mc = _COMPILE.search(line)
    if mc:
      init_s, compile_s = float(mc.group(1)), float(mc.group(2))
    if "stopped:" in line:
      stop_line = line.strip()
  rc = proc.wait()
  total_s = time.perf_counter() - t0
  recs = []
  path = os.path.join(out_dir, "run", "metrics.jsonl")
  if os.path.isfile(path):
    with open(path) as f:
      recs = [json.loads(l) for l in f if l.strip()]
  if rc != 0 or not recs:
    raise RuntimeError(f"train.py exited {rc} with {len(recs)} records; last output:\n" + "\n".join(tail))
  if target is None:
    from mjx_quad.config import EnvConfig
    from mjx_quad.sim.rewards import DEFAULT_TARGET_RETURN
    target = DEFAULT_TARGET_RETURN[EnvConfig().reward]
  curve = []
  for i, r in enumerate(recs):
    ret = r.get("recent_return")
    ret = None if ret is None or (isinstance(ret, float) and math.isnan(ret)) else float(ret)
    curve.append({"t": stamps[i] if i < len(stamps) else None, "wall_s": r["wall_s"],
                  "env_steps": r["env_steps"], "episodes": r["episodes"], "recent_return": ret,
                  "env_steps_per_s": r["env_steps_per_s"], "fall_rate": r.get("fall_rate")})

  def first_reaching(level):
    for p in curve:
      if p["recent_return"] is not None and p["episodes"] >= RECENT and p["recent_return"] >= level:
        return p["t"] if p["t"] is not None else p["wall_s"]
    return None

  rets = [p["recent_return"] for p in curve if p["recent_return"] is not None]
  rates = [p["env_steps_per_s"] for p in curve[1:]] or [curve[0]["env_steps_per_s"]]
  row = {"row": "gait", "num_envs": 4 if smoke else num_envs, "budget_s": budget_s, "target_return": target,
         "time_to_target_s": first_reaching(target), "reached": first_reaching(target) is not None,
         "launch_to_first_line_s": first_line_s, "init_s": init_s, "compile_s": compile_s,
         "first_log_s": stamps[0] if stamps else None, "total_s": total_s,
         "best_recent_return": max(rets) if rets else None,
         "final_recent_return": rets[-1] if rets else None,
         "env_steps": curve[-1]["env_steps"], "env_steps_per_s": sorted(rates)[len(rates) // 2],
         "stop": stop_line, "command": " ".join(args[1:]), "curve": curve}
  for level in levels:
    row[f"time_to_return_{level:g}_s"] = first_reaching(level)
  return row
