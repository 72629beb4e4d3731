"""Imports `mujoco.mjx` without its start-up noise.

mujoco-mjx 3.17 prints "Failed to import warp: ..." and "Failed to import
mujoco_warp: ..." on import wherever the optional MuJoCo Warp backend is not
installed (our default `impl` does not need it). `mjx()` imports the module with
those two lines dropped; anything else it prints is passed through.
"""
from __future__ import annotations

import contextlib
import io
import sys

_NOISE = ("Failed to import warp", "Failed to import mujoco_warp")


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
