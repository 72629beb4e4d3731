"""The gait eval and the gait stop rule: what "the robot walks" means, pinned.

GaitStop is pure host logic, tested on hand-made eval summaries. GaitEval is tested on physics:
a robot whose policy holds the standing pose (action 0) stays up and barely moves (it settles by
~2 cm in the first second), so over a 10 s eval with a
target speed of 0 it succeeds, its speed is ~0 and it drifts by millimetres at most; its
eval-case list follows the training fault spec.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad import gait_eval, stopping
from mjx_quad.config import EnvConfig
from mjx_quad.env import QuadrupedEnv


def S(min_s, mean_s=None):
  return {"min_success": min_s, "mean_success": min_s if mean_s is None else mean_s}


def test_gait_stop_needs_the_worst_case_twice_in_a_row():
  g = stopping.GaitStop(2, threshold=0.95, consecutive=2)
  g.update([S(0.96), S(0.5, 0.97)], 10.0, 100)   # learner 1: mean high, worst case low
  assert g.reached == [None, None]
  g.update([S(0.90), S(0.94, 0.99)], 20.0, 200)  # learner 0's streak broken
  g.update([S(0.95), S(0.94, 0.99)], 30.0, 300)
  assert g.reached == [None, None] and not g.all_reached
  g.update([S(1.0), S(0.95)], 40.0, 400)
  assert g.reached[0] == {"wall_s": 40.0, "env_steps": 400} and g.reached[1] is None
  g.update([S(0.2), S(0.96)], 50.0, 500)         # a later failure does not undo a reached gait
  assert g.reached[0]["wall_s"] == 40.0 and g.reached[1] == {"wall_s": 50.0, "env_steps": 500}
  assert g.all_reached
  # best eval: worst case first, then mean; the learner to export reached its gait first
  assert g.best[0]["summary"]["min_success"] == 1.0 and g.best[0]["wall_s"] == 40.0
  assert g.best_learner() == 0


def test_gait_stop_best_learner_without_a_gait_is_the_best_score():
  g = stopping.GaitStop(3)
  improved = g.update([S(0.1), S(0.6, 0.7), S(0.6, 0.8)], 1.0, 1)
  assert improved == [0, 1, 2]
  assert g.best_learner() == 2
  assert g.update([S(0.05), S(0.7), S(0.5)], 2.0, 2) == [1]
  assert g.best_learner() == 1


def test_eval_cases_follow_the_training_fault():
  # a ranged onset: the lower bound and 0.2 s after it (the seed-onset scenario), where it fits
  assert gait_eval.cases_for(EnvConfig(fault="FR_knee:free@0..12")) == ["FR_knee:free@0", "FR_knee:free@0.2", "none"]
  assert gait_eval.cases_for(EnvConfig(fault="FR_knee:free@1..1.1")) == ["FR_knee:free@1", "none"]
  assert gait_eval.cases_for(EnvConfig(fault="FR_knee:free@0..5,FL_hip:locked@1..3")) == [
      "FR_knee:free@0,FL_hip:locked@1", "FR_knee:free@0.2,FL_hip:locked@1.2", "none"]
  assert gait_eval.cases_for(EnvConfig(fault="FR_knee:free@0.2")) == ["FR_knee:free@0.2", "none"]
  assert gait_eval.cases_for(EnvConfig(fault="none")) == ["none"]
  cases = gait_eval.cases_for(EnvConfig(fault="random"))
  assert len(cases) == 25 and cases[0] == "none" and "RL_knee:locked" in cases


@pytest.mark.slow
def test_standing_robot_succeeds_at_zero_target_speed():
  env = QuadrupedEnv(EnvConfig(fault="FR_abd:locked@0..1", target_speed=0.0))  # 10 s
  assert gait_eval.cases_for(env.config) == ["FR_abd:locked@0", "FR_abd:locked@0.2", "none"]
  # a third case collapses: with all four knees free the legs fold under the body's weight
  collapse = "FR_knee:free,FL_knee:free,RR_knee:free,RL_knee:free"
  ge = gait_eval.GaitEval(env, gait_eval.cases_for(env.config) + [collapse], episodes=2)
  assert ge.band == gait_eval.MIN_SPEED_BAND
  m = jax.device_get(jax.jit(lambda inp: ge.run(lambda obs: jnp.zeros((obs.shape[0], 12)), inp))(ge.inputs))
  assert m["success"].shape == (4,)
  np.testing.assert_array_equal(m["fell"], [0.0, 0.0, 0.0, 1.0])
  np.testing.assert_array_equal(m["success"], [1.0, 1.0, 1.0, 0.0])  # fallen: no success, whatever its speed
  assert np.all(np.abs(m["speed"][:3]) < 0.01)    # 10 s of standing: settling moves it ~2 cm, no walk
  assert np.all(m["drift"][:3] < 0.01)            # lateral drift below 1 cm
  assert np.isnan(m["speed"][3])                  # speed and drift count robots that stayed up only
