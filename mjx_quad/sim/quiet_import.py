"""Imports `mujoco.mjx` without its start-up noise.

mujoco-mjx 3.17 prints "Failed to import warp: ..." and "Failed to import
mujoco_warp: ..." on import wherever the optional MuJoCo Warp backend is not
installed (our default `impl` does not need it). `mjx()` imports the module with
those two lines dropped; anything else it prints is passed through.

`warp_init(warp)` initialises warp-lang (`impl="warp"`) without the line its native code writes
to stderr on every machine without an NVIDIA driver ("Warp CUDA warning: Could not find or load
the NVIDIA CUDA driver"), where the run's header already says it runs on the CPU; anything else
it writes is passed through.
"""
from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile

_NOISE = ("Failed to import warp", "Failed to import mujoco_warp")
WARP_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"


def mjx():
  if "mujoco.mjx" in sys.modules:
    return sys.modules["mujoco.mjx"]
  buf = io.StringIO()
  with contextlib.redirect_stdout(buf):
    from mujoco import mjx as module
  for line in buf.getvalue().splitlines():
    if not line.startswith(_NOISE):
      print(line)
  return module


def warp_init(warp) -> None:
  _filter_fd2(warp.init, WARP_NO_DRIVER)


def _filter_fd2(fn, drop: str) -> None:
  """Runs fn with file descriptor 2 (where native code's fprintf(stderr) goes) captured, then
  writes what it printed back to stderr less the lines containing `drop`."""
  sys.stderr.flush()
  saved = os.dup(2)
  with tempfile.TemporaryFile() as tmp:
    os.dup2(tmp.fileno(), 2)
    try:
      fn()
    finally:
      sys.stderr.flush()
      os.dup2(saved, 2)
      os.close(saved)
      tmp.seek(0)
      kept = [l for l in tmp.read().decode(errors="replace").splitlines(keepends=True) if drop not in l]
      if kept:
        sys.stderr.write("".join(kept))
        sys.stderr.flush()
