"""How every figure is measured: AOT compile timed apart, warm-up, median of repeats.

    m = measure(jitted_fn, state, repeats=5, min_repeat_s=0.5)
    m.compile_s        lowering + XLA compilation (jax.jit(...).lower(state).compile())
    m.call_s           median seconds per call over `repeats` repeats, after warm-up
    m.state            the state after the last call (feed it to the next row or drop it)

`fn` maps state -> state (chained, so donated buffers are never reused); each repeat runs
`calls` back-to-back calls, chosen so a repeat lasts about `min_repeat_s`, and ends with
`jax.block_until_ready`. Also: device and version facts, device memory, executable memory.
"""
from __future__ import annotations

import dataclasses
import os
import platform
import statistics
import sys
import time
from typing import Any, Callable, Dict, List, Optional

import jax


@dataclasses.dataclass
class Measurement:
  compile_s: float
  call_s: float                    # median seconds per call
  calls_per_repeat: int
  repeat_s: List[float]            # per-call seconds of each repeat
  first_call_s: float              # the first (warm-up) call after compilation
  state: Any = dataclasses.field(repr=False, default=None)
  executable: Dict[str, float] = dataclasses.field(default_factory=dict)

  def summary(self) -> Dict[str, Any]:
    spread = (max(self.repeat_s) - min(self.repeat_s)) / self.call_s if self.call_s > 0 else 0.0
    return {"compile_s": self.compile_s, "call_s": self.call_s, "calls_per_repeat": self.calls_per_repeat,
            "repeats": len(self.repeat_s), "repeat_call_s": self.repeat_s, "spread": spread,
            "first_call_s": self.first_call_s, **{f"exe_{k}": v for k, v in self.executable.items()}}


def executable_memory(compiled) -> Dict[str, float]:
  """Bytes the compiled executable needs (arguments, outputs, temporaries), where XLA tells."""
  try:
    ma = compiled.memory_analysis()
  except Exception:  # not every backend implements it
    return {}
  if ma is None:
    return {}
  out = {}
  for name in ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes",
               "alias_size_in_bytes", "generated_code_size_in_bytes"):
    v = getattr(ma, name, None)
    if v is not None:
      out[name.replace("_size_in_bytes", "_mib")] = float(v) / 2**20
  return out


def compile_aot(jitted, *args):
  """(compiled, seconds): lowers and compiles `jitted` for these arguments, nothing run."""
  t0 = time.perf_counter()
  compiled = jitted.lower(*args).compile()
  return compiled, time.perf_counter() - t0


def measure(jitted: Callable, state: Any, repeats: int = 5, min_repeat_s: float = 0.5,
            max_calls: int = 1000, select: Callable[[Any], Any] = lambda out: out,
            before_timing: Optional[Callable[[Callable, Any], Any]] = None) -> Measurement:
  """Compiles `jitted` (jax.jit-wrapped) for `state`, warms up, times `repeats` repeats.

  select: picks the next call's input from a call's output (e.g. `lambda o: o[0]` for
    fn(ts) -> (ts, metrics)); the last full output is returned as `Measurement.state`.
  before_timing: optional (compiled, out) -> out run after the warm-up call, e.g. more calls
    until the replay buffer holds a minibatch.
  """
  compiled, compile_s = compile_aot(jitted, state)
  t0 = time.perf_counter()
  out = compiled(state)
  jax.block_until_ready(out)
  first = time.perf_counter() - t0
  if before_timing is not None:
    out = before_timing(compiled, out)
    jax.block_until_ready(out)
  # one timed call sets how many calls make a repeat of about min_repeat_s
  t0 = time.perf_counter()
  out = compiled(select(out))
  jax.block_until_ready(out)
  one = max(time.perf_counter() - t0, 1e-9)
  calls = int(min(max_calls, max(1, round(min_repeat_s / one))))
  per_call = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    for _ in range(calls):
      out = compiled(select(out))
    jax.block_until_ready(out)
    per_call.append((time.perf_counter() - t0) / calls)
  return Measurement(compile_s=compile_s, call_s=statistics.median(per_call), calls_per_repeat=calls,
                     repeat_s=per_call, first_call_s=first, state=out,
                     executable=executable_memory(compiled))


def device_memory() -> Dict[str, float]:
  """Device memory (MiB) where the backend reports it (GPU): peak is process-wide, monotone."""
  try:
    stats = jax.devices()[0].memory_stats() or {}
  except Exception:
    return {}
  out = {}
  for k in ("peak_bytes_in_use", "bytes_in_use", "bytes_limit"):
    if k in stats:
      out[k.replace("bytes_", "").replace("_bytes", "") + "_mib"] = stats[k] / 2**20
  return out


def git_commit(root: str) -> Optional[str]:
  """The checked-out commit, read from .git files (no git process); $MJX_QUAD_GIT_COMMIT wins."""
  env = os.environ.get("MJX_QUAD_GIT_COMMIT")
  if env:
    return env
  git = os.path.join(root, ".git")
  try:
    if os.path.isfile(git):  # a worktree: "gitdir: <path>"
      with open(git) as f:
        git = f.read().split(":", 1)[1].strip()
    with open(os.path.join(git, "HEAD")) as f:
      head = f.read().strip()
    if not head.startswith("ref:"):
      return head
    ref = head.split(":", 1)[1].strip()
    for base in (git, _common_dir(git)):
      p = os.path.join(base, ref)
      if os.path.isfile(p):
        with open(p) as f:
          return f.read().strip()
      packed = os.path.join(base, "packed-refs")
      if os.path.isfile(packed):
        with open(packed) as f:
          for line in f:
            parts = line.split()
            if len(parts) == 2 and parts[1] == ref:
              return parts[0]
  except (OSError, IndexError):
    return None
  return None


def _common_dir(git: str) -> str:
  p = os.path.join(git, "commondir")
  if os.path.isfile(p):
    with open(p) as f:
      return os.path.normpath(os.path.join(git, f.read().strip()))
  return git


def _cpu_model() -> Optional[str]:
  try:
    with open("/proc/cpuinfo") as f:
      for line in f:
        if line.startswith("model name"):
          return line.split(":", 1)[1].strip()
  except OSError:
    pass
  return platform.processor() or None


def environment_facts(root: str) -> Dict[str, Any]:
  import brax
  import flax
  import mujoco
  import numpy as np
  import optax
  from mujoco import mjx  # noqa: F401  (the version is the distribution's)
  try:
    from importlib.metadata import version
    mjx_version = version("mujoco-mjx")
  except Exception:
    mjx_version = None
  dev = jax.devices()[0]
  return {
      "device": getattr(dev, "device_kind", str(dev)), "platform": dev.platform,
      "num_devices": jax.device_count(), "cpu_count": os.cpu_count(),
      "host": platform.node(), "python": sys.version.split()[0],
      "jax": jax.__version__, "mujoco": mujoco.__version__, "mujoco_mjx": mjx_version,
      "brax": brax.__version__, "flax": flax.__version__, "optax": optax.__version__,
      "numpy": np.__version__, "git_commit": git_commit(root), "cpu_model": _cpu_model(),
      "xla_flags": os.environ.get("XLA_FLAGS", ""),
  }
