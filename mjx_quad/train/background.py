"""A function run in a daemon thread, its error re-raised where it is awaited.

The tools compile what they will need next while the device or the compiler is busy with something
else: the runner compiles the gait eval beside the first iteration's compile, the peers benchmark
compiles our training iteration while its step-0 eval runs. XLA compiles outside the GIL, so the two
proceed side by side on a machine with spare cores (a GPU host; on a 2-core CPU they share the
cores, and callers keep it off there).
"""
from __future__ import annotations

import threading
import time


class Background(threading.Thread):
  """fn(*args) in a daemon thread; `wait` joins it, re-raises what it raised, and returns its value.
  `seconds`: how long fn ran (None until it has returned or raised)."""

  def __init__(self, fn, *args):
    super().__init__(daemon=True)
    self.fn, self.args, self.error, self.value, self.seconds = fn, args, None, None, None
    self.start()

  def run(self):
    t = time.perf_counter()
    try:
      self.value = self.fn(*self.args)
    except BaseException as e:  # noqa: BLE001  (re-raised in the caller's thread by wait)
      self.error = e
    finally:  # as threading.Thread does with its target: the arguments are not kept alive
      self.fn = self.args = None
      self.seconds = time.perf_counter() - t

  def wait(self):
    self.join()
    if self.error is not None:
      raise self.error
    return self.value
