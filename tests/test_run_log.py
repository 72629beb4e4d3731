"""The progress lines a user reads (mjx_quad.train.run_log)."""
from __future__ import annotations

import math

from mjx_quad.train import run_log


def test_eval_line_says_all_fell_instead_of_a_nan_speed():
  s = {"min_success": 0.0, "mean_success": 0.5, "com_dx_mm": math.nan, "com_dy_mm": math.nan,
       "a/success": 0.0, "a/speed": math.nan, "none/success": 1.0, "none/speed": 0.2014}
  line = run_log.eval_line(12.34, [s], ["a", "none"])
  assert line == "[   12.3s] gait eval: success min 0% mean 50% | a: 0% all fell none: 100% v +0.201"
  s.update(com_dx_mm=7.4, com_dy_mm=5.6)
  assert run_log.eval_line(1.0, [s], ["none"]).endswith("none: 100% v +0.201 | COM vs healthy dx 7 dy 6 mm")
  two = run_log.eval_line(1.0, [s, dict(s, min_success=0.96)], ["none"])
  assert two.endswith("worst-case success per learner: 0% 96%")


def test_stat_of_a_population_is_median_and_range_and_nan_is_na():
  assert run_log._stat([1.0, 3.0, 2.0, math.nan], ".1f") == "2.0 [1.0,3.0]"
  assert run_log._stat([math.nan], ".1f") == "n/a" and run_log._stat(None, ".1f") == "n/a"
