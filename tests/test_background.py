"""mjx_quad.train.background.Background: the value, the error re-raised where awaited, and how long it ran."""
from __future__ import annotations

import time

import pytest

from mjx_quad.train.background import Background


def test_value_error_and_seconds():
  b = Background(lambda x: (time.sleep(0.05), x + 1)[1], 41)
  assert b.wait() == 42 and 0.05 <= b.seconds < 5.0
  assert b.fn is None and b.args is None  # the arguments are not kept alive after the run
  def boom():
    time.sleep(0.02)
    raise KeyError("bad")
  b = Background(boom)
  with pytest.raises(KeyError, match="bad"):
    b.wait()
  assert 0.02 <= b.seconds < 5.0  # timed even when fn raised
