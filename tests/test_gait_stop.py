"""The gait eval and the gait stop rule: what "the robot walks" means, pinned.

GaitStop is pure host logic, tested on hand-made eval summaries, and so is when it asks for a
confirming eval (at the next iteration, on fresh starts: `Trainer.eval_inputs`, tested on its keys;
the runner's part: tests/test_gait_confirm.py). GaitEval is tested on physics:
a robot whose policy holds the standing pose (action 0) stays up and barely moves (it settles by
~2 cm in the first second), so over a 10 s eval with a
target speed of 0 it succeeds, its speed is ~0 and it drifts by millimetres at most; its
eval-case list follows the training fault spec.
"""
from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.evaluate import gait as gait_eval
from mjx_quad.train import flags, stopping
from mjx_quad.train import trainer as training
from mjx_quad.config import EnvConfig
from mjx_quad.sim.env import QuadrupedEnv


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


PASS, FAIL = S(0.96), S(0.5)


def test_a_pass_is_confirmed_at_the_next_eval_and_a_failed_confirmation_returns_to_the_period():
  # issue 56: after a passing eval the runner runs the next one at the next iteration (confirm_next)
  # instead of a whole eval period later; before, nothing asked for it (every eval waited the period)
  g = stopping.GaitStop(1, threshold=0.95, consecutive=2, confirm_soon=True)
  assert g.confirm_next is False                 # before any eval: the period
  g.update([FAIL], 1.0, 10)
  assert not g.confirm_next                      # nothing to confirm
  g.update([PASS], 2.0, 20)
  assert g.confirm_next and g.reached == [None]  # one pass is not the gait: confirm it at once
  g.update([FAIL], 2.1, 21)                      # the confirmation fails: back to the period
  assert not g.confirm_next and g.streak == [0] and g.back_to_back == 1
  g.update([PASS], 3.0, 30)                      # the period's next eval passes: confirm at once
  assert g.confirm_next and g.back_to_back == 0
  g.update([PASS], 3.1, 31)                      # two passes in a row: the gait, at the confirming eval
  assert g.reached == [{"wall_s": 3.1, "env_steps": 31}] and g.all_reached and not g.confirm_next
  # without confirm_soon (stop_on 'return' / 'none') every eval keeps the period
  h = stopping.GaitStop(1, consecutive=2)
  h.update([PASS], 1.0, 1)
  assert not h.confirm_next


def test_a_confirmation_chain_needs_the_configured_passes_in_a_row():
  # consecutive 3: two confirming evals back to back, each one needed; then no more
  g = stopping.GaitStop(1, consecutive=3, confirm_soon=True)
  for t in (1, 2):
    g.update([PASS], float(t), t)
    assert g.confirm_next and g.reached == [None]
  g.update([PASS], 3.0, 3)
  assert g.reached[0]["env_steps"] == 3 and not g.confirm_next
  # a pass, a pass, a failure: the streak starts again from the period's next eval
  g = stopping.GaitStop(1, consecutive=3, confirm_soon=True)
  g.update([PASS], 1.0, 1), g.update([PASS], 2.0, 2), g.update([FAIL], 3.0, 3)
  assert not g.confirm_next and g.streak == [0] and g.reached == [None]
  # consecutive 1: a pass is the gait, nothing to confirm
  g = stopping.GaitStop(1, consecutive=1, confirm_soon=True)
  g.update([PASS], 1.0, 1)
  assert g.all_reached and not g.confirm_next


def test_confirm_next_is_a_pure_rule_of_the_streaks():
  c = stopping.confirm_next
  assert c([1], [None], 2, 0) and not c([0], [None], 2, 0)
  assert not c([1], [None], 2, 1)                # a chain of consecutive - 1 confirmations at most
  assert c([2], [None], 3, 1) and not c([2], [None], 3, 2)
  assert not c([1], [{"wall_s": 0.0, "env_steps": 0}], 2, 0)  # reached already: nothing to confirm
  top = stopping.MAX_BACK_TO_BACK + 1
  assert c([1], [None], top, 0) and c([top - 1], [None], top, top - 2)
  # a stop that needs more evals than that (`precise`: 1000, training on to the time cap) keeps the
  # period between all of them: back to back they would leave no time to train
  assert not c([1], [None], top + 1, 0) and not c([1], [None], 1000, 0)
  assert f"N <= {top}" in next(f[4] for f in flags.FLAGS if f[0] == "--gait-consecutive")


def test_a_population_confirms_while_a_learner_short_of_its_gait_has_passed():
  # every learner must pass; a confirmation is asked for any learner with a streak begun
  g = stopping.GaitStop(2, consecutive=2, confirm_soon=True)
  g.update([PASS, FAIL], 1.0, 1)
  assert g.confirm_next                          # learner 0 to confirm
  g.update([PASS, PASS], 1.1, 2)                 # learner 0 confirmed; learner 1 passes now
  assert g.reached[0] == {"wall_s": 1.1, "env_steps": 2} and g.reached[1] is None
  assert not g.confirm_next  # a chain is consecutive - 1 evals long: learner 1's pass waits the period
  g.update([FAIL, PASS], 2.0, 3)                 # the period's eval: learner 1's second pass in a row
  assert g.all_reached and not g.confirm_next    # (learner 0's failure does not undo its gait)
  # learners passing in turn do not chain evals without end
  g = stopping.GaitStop(2, consecutive=2, confirm_soon=True)
  g.update([PASS, FAIL], 1.0, 1)
  g.update([FAIL, PASS], 1.1, 2)
  assert not g.confirm_next and g.reached == [None, None]
  g.update([FAIL, PASS], 2.0, 3)                 # the period's eval: learner 1's second pass in a row
  assert g.reached == [None, {"wall_s": 2.0, "env_steps": 3}] and not g.confirm_next
  g.update([PASS, FAIL], 3.0, 4)                 # learner 0 passes: the last one short of its gait
  assert g.confirm_next
  g.update([PASS, FAIL], 3.1, 5)
  assert g.all_reached and not g.confirm_next
  # the best eval of each learner is kept across confirming evals as across the others
  assert g.best[0]["wall_s"] == 1.0 and g.best[1]["wall_s"] == 1.1


def test_a_confirming_eval_runs_on_fresh_starts():
  # Trainer.eval_inputs on a stand-in trainer (no env, no compile): starts 0 are the fixed starts
  # (the same at every eval); any other value draws new ones, the same E in every case, faults kept
  E, cases = 3, ["FR_knee:free@0", "FR_knee:free@0.2", "none"]
  base_keys = jnp.tile(jax.random.split(jax.random.PRNGKey(gait_eval.EVAL_SEED), E), (len(cases), 1))
  fault = jnp.arange(len(cases) * E)  # stands in for the FaultState leaves: passed on untouched
  stand_in = types.SimpleNamespace(gait=types.SimpleNamespace(
      inputs=gait_eval.Inputs(keys=base_keys, fault=fault), episodes=E, cases=cases))
  inputs = lambda starts: training.Trainer.eval_inputs(stand_in, starts)
  assert inputs(0) is stand_in.gait.inputs
  a, b = inputs(7), inputs(8)
  for x in (a, b):
    assert x.keys.shape == base_keys.shape and x.keys.dtype == base_keys.dtype and x.fault is fault
    k = np.asarray(x.keys).reshape(len(cases), E, -1)
    assert (k == k[:1]).all()                      # the same starts in every case (the COM pairs)
    assert len({tuple(r) for r in k[0]}) == E      # E distinct starts
  keys = [{tuple(r) for r in np.asarray(x.keys)[:E]} for x in (inputs(0), a, b)]
  assert not (keys[0] & keys[1]) and not (keys[0] & keys[2]) and not (keys[1] & keys[2])
  np.testing.assert_array_equal(np.asarray(inputs(7).keys), np.asarray(a.keys))  # deterministic


def test_gait_stop_best_learner_without_a_gait_is_the_best_score():
  g = stopping.GaitStop(3)
  improved = g.update([S(0.1), S(0.6, 0.7), S(0.6, 0.8)], 1.0, 1)
  assert improved == [0, 1, 2]
  assert g.best_learner() == 2
  assert g.update([S(0.05), S(0.7), S(0.5)], 2.0, 2) == [1]
  assert g.best_learner() == 1


def test_com_deviation_breaks_ties_in_success():
  cases = ["FR_knee:free@0", "FR_knee:free@0.2", "none"]
  # com_dx / com_dy in m per case: the worst faulty case against the seed's 8 / 5 mm
  m = {"success": np.ones(3), "fell": np.zeros(3), "speed": np.full(3, 0.2), "drift": np.zeros(3),
       "com_dx": np.array([0.004, 0.016, 0.0]), "com_dy": np.array([0.010, 0.001, 0.0])}
  s = gait_eval.summary(m, cases)
  assert s["com_ratio"] == pytest.approx(2.0)  # max(4/8, 10/5, 16/8, 1/5)
  assert s["com_dx_mm"] == pytest.approx(16.0) and s["com_dy_mm"] == pytest.approx(10.0)
  closer = gait_eval.summary(dict(m, com_dx=np.array([0.004, 0.006, 0.0])), cases)
  assert closer["com_ratio"] == pytest.approx(2.0)  # dy 10 mm still the worst
  closer = gait_eval.summary(dict(m, com_dy=np.array([0.002, 0.001, 0.0])), cases)
  assert closer["com_ratio"] == pytest.approx(2.0)  # dx 16 mm now the worst
  best = gait_eval.summary(dict(m, com_dx=np.array([0.004, 0.006, 0.0]), com_dy=np.array([0.002, 0.001, 0.0])), cases)
  assert best["com_ratio"] == pytest.approx(0.75)
  unmeasured = gait_eval.summary(dict(m, com_dx=np.full(3, np.nan), com_dy=np.full(3, np.nan)), cases)
  assert np.isnan(unmeasured["com_ratio"]) and np.isnan(unmeasured["com_dx_mm"])
  worse_gait = gait_eval.summary(dict(m, success=np.array([0.9, 1.0, 1.0])), cases)
  # success first; at equal success the closer path; an eval without a COM measure last
  assert gait_eval.score(worse_gait) < gait_eval.score(unmeasured) < gait_eval.score(s) < gait_eval.score(best)
  g = stopping.GaitStop(1)
  assert g.update([s], 1.0, 1) == [0]
  assert g.update([unmeasured], 2.0, 2) == [] and g.update([best], 3.0, 3) == [0]
  assert g.best[0]["wall_s"] == 3.0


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
  # COM deviation against the healthy case (index 2), robot by robot from the same start: the
  # healthy robot against itself is exactly 0, the fallen case has none; recomputed here from the
  # raw COM paths of the same batch
  np.testing.assert_array_equal(m["com_dx"][2], 0.0)
  assert np.isnan(m["com_dx"][3]) and np.isnan(m["com_dy"][3])

  def com_paths(inp):
    st = jax.vmap(env.reset)(inp.keys, inp.fault)

    def body(st, _):
      nxt = jax.vmap(env.step)(st, jnp.zeros((st.obs.shape[0], 12)))
      return nxt, nxt.pipeline_state.subtree_com[:, env.robot.torso_id, :2]
    return jax.lax.scan(body, st, None, length=ge.steps)[1]

  xy = np.asarray(jax.jit(com_paths)(ge.inputs)).reshape(ge.steps, 4, 2, 2)  # [T, case, robot, xy]
  for c in (0, 1):
    dev = np.abs(xy[:, c] - xy[:, 2]).max(axis=0)  # [robot, xy]
    assert dev.max() > 1e-5  # the locked abduction moves the standing robot a little
    np.testing.assert_allclose([m["com_dx"][c], m["com_dy"][c]], dev.mean(axis=0), atol=1e-6)
  assert np.all(m["com_dx"][:2] < 0.01) and np.all(m["com_dy"][:2] < 0.01)
