"""Balanced fault sampling and the curriculum (faults.sample weights / onset scale, fault_mix.py).

Targets are worked out by hand from the definitions in fault_mix.py's docstring.
"""
from __future__ import annotations

import jax
import numpy as np
import pytest

from mjx_quad.train import fault_mix
from mjx_quad.sim import faults
from mjx_quad.config import FaultConfig

N = 24_000
CFG = FaultConfig(healthy_prob=0.1, locked_prob=0.5, onset_range_s=(0.0, 5.0))
NAMES = faults.condition_names()


def _draw(cfg, weights=None, scale=None, seed=0, n=N):
  spec = faults.parse_spec("random")
  keys = jax.random.split(jax.random.PRNGKey(seed), n)
  f = jax.jit(jax.vmap(lambda k: faults.sample(spec, cfg, k, weights, scale)))(keys)
  return {k: np.asarray(getattr(f, k)) for k in ("free", "locked", "onset_s")}


def _condition_shares(f):
  """Share of each condition of faults.condition_names() among n single-fault draws."""
  counts = np.zeros(faults.NUM_CONDITIONS)
  healthy = ~(f["free"] | f["locked"]).any(1)
  counts[0] = healthy.sum()
  for j in range(12):
    counts[1 + 2 * j] = f["free"][:, j].sum()
    counts[2 + 2 * j] = f["locked"][:, j].sum()
  return counts / len(healthy)


def test_condition_names_are_the_matrix_order():
  from mjx_quad.evaluate import matrix_specs
  assert NAMES == tuple(matrix_specs()) and len(NAMES) == faults.NUM_CONDITIONS == 25


def test_prior_weights_by_hand():
  w = faults.prior_weights(CFG)
  assert w[0] == pytest.approx(0.1)
  np.testing.assert_allclose(w[1:], 0.9 / 12 * 0.5, rtol=1e-6)  # 0.0375 each
  w = faults.prior_weights(FaultConfig(healthy_prob=0.2, locked_prob=0.25, joints=("FR_knee", "RL_hip")))
  expect = np.zeros(25)
  expect[0] = 0.2
  expect[NAMES.index("FR_knee:free")] = expect[NAMES.index("RL_hip:free")] = 0.8 / 2 * 0.75
  expect[NAMES.index("FR_knee:locked")] = expect[NAMES.index("RL_hip:locked")] = 0.8 / 2 * 0.25
  np.testing.assert_allclose(w, expect, rtol=1e-6)


def test_weighted_sampler_follows_the_weights():
  w = np.zeros(25, np.float32)
  w[0], w[NAMES.index("FR_knee:locked")], w[NAMES.index("RL_hip:free")] = 2.0, 5.0, 3.0  # not normalised
  shares = _condition_shares(_draw(CFG, w))
  expect = w / w.sum()
  sigma = np.sqrt(expect * (1 - expect) / N)
  assert np.all(np.abs(shares - expect) <= 5 * sigma + 1e-12), (shares, expect)


def test_prior_weights_reproduce_the_unweighted_law():
  a = _condition_shares(_draw(CFG, None, seed=1))
  b = _condition_shares(_draw(CFG, faults.prior_weights(CFG), seed=2))
  p = faults.prior_weights(CFG)
  sigma = np.sqrt(p * (1 - p) / N)
  assert np.all(np.abs(a - p) <= 5 * sigma) and np.all(np.abs(b - p) <= 5 * sigma)


def test_weights_skip_ineligible_joints_and_keep_the_second_joint_rule():
  cfg = FaultConfig(healthy_prob=0.0, max_joints=2, joints=("FR_knee", "RL_hip", "RR_knee"))
  w = np.ones(25, np.float32)  # weight on every fault condition, but only 3 joints may fail
  w[0] = 0.0
  f = _draw(cfg, w, n=4000)
  failed = f["free"] | f["locked"]
  allowed = np.zeros(12, bool)
  allowed[[faults.robot.joint_index(j) for j in cfg.joints]] = True
  assert not failed[:, ~allowed].any() and failed.any(1).all()
  assert 0.35 < np.mean(failed.sum(1) == 2) < 0.65  # n uniform in 1..2
  legs = faults.LEG_OF
  assert all(len(set(legs[np.flatnonzero(r)])) == r.sum() for r in failed[:500])  # one joint per leg


def test_healthy_weight_counts_even_at_healthy_prob_0():
  cfg = FaultConfig(healthy_prob=0.0)
  w = fault_mix.weights(cfg, None, 0.0, share=0.5)  # the curriculum's start: half the robots healthy
  f = _draw(cfg, w, n=4000)
  healthy = ~(f["free"] | f["locked"]).any(1)
  assert abs(healthy.mean() - 0.5) < 0.04


def test_onset_scale_narrows_the_onset_range():
  f = _draw(CFG, None, scale=np.float32(0.2), n=4000)
  on = f["onset_s"][np.isfinite(f["onset_s"])]
  assert on.max() <= 1.0 + 1e-6 and abs(on.mean() - 0.5) < 0.03  # uniform on [0, 0.2 x 5 s]
  f = _draw(CFG, None, scale=np.float32(0.0), n=500)
  assert np.all(f["onset_s"][np.isfinite(f["onset_s"])] == 0.0)


def test_balance_weights_by_hand():
  s = np.ones(25)
  s[NAMES.index("FR_knee:free")] = 0.0  # the one condition the policy fails
  w = fault_mix.weights(CFG, s, balance=0.5, share=0.9)
  # faulty shares: 0.5 x 1/24 + 0.5 x 1.05 / (1.05 + 23 x 0.05) = 0.020833 + 0.238636
  assert w[NAMES.index("FR_knee:free")] == pytest.approx(0.9 * (0.5 / 24 + 0.5 * 1.05 / 2.2), rel=1e-5)
  assert w[NAMES.index("RL_hip:locked")] == pytest.approx(0.9 * (0.5 / 24 + 0.5 * 0.05 / 2.2), rel=1e-5)
  assert w[0] == pytest.approx(0.1) and w.sum() == pytest.approx(1.0)
  np.testing.assert_allclose(fault_mix.weights(CFG, s, balance=0.0, share=0.9), faults.prior_weights(CFG),
                             rtol=1e-6)  # off: the sampler's own law


def test_curriculum_level_share_and_onset_scale():
  s = np.full(25, 0.5)
  s[0] = 1.0  # the healthy case does not count
  w, scale, level = fault_mix.update(CFG, 0.0, True, s, level=0.2)
  assert level == pytest.approx(0.5) and scale == pytest.approx(0.5)
  assert 1.0 - w[0] == pytest.approx(0.5 + (0.9 - 0.5) * 0.5)  # share rises linearly to 1 - healthy_prob
  _, scale, level = fault_mix.update(CFG, 0.0, True, np.zeros(25), level=0.5)
  assert level == 0.5 and scale == 0.5  # never decreases
  w, scale, level = fault_mix.update(CFG, 0.0, False, np.zeros(25), level=0.0)
  assert scale == 1.0 and w[0] == pytest.approx(0.1)  # no curriculum: full range and share
  w0, s0 = fault_mix.initial(CFG, 0.0, True)
  assert s0 == 0.0 and 1.0 - w0[0] == pytest.approx(0.5)
  with pytest.raises(ValueError, match="25"):
    fault_mix.update(CFG, 0.5, False, np.ones(2), 0.0)


@pytest.mark.slow
def test_runner_steers_the_robots_fault_mix_from_each_eval(tmp_path, monkeypatch):
  """A tiny 'random' run with balance and curriculum: after every eval the robots' weights and
  onset scale are fault_mix.update of that eval's per-case success (recomputed here). Its fresh
  run takes a GPU's start (the iteration compiled from `Trainer.state_shapes()` beside init, then
  fed the states that the mix rewrites); the resumed one compiles when first called."""
  from mjx_quad.train import runner
  monkeypatch.setattr(runner, "compiles_beside_init", lambda multi_process, resume, n: not resume)
  from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
  fc = FaultConfig(healthy_prob=0.1, onset_range_s=(0.0, 0.2))
  env = EnvConfig(fault="random", fault_sampler=fc, episode_steps=6, target_speed=0.0)
  td3 = TD3Config(actor_hidden=(16,), critic_hidden=(16,))
  tc = TrainConfig(num_envs=4, env_steps_per_iter=2, updates_per_iter=1, batch_size=8, buffer_size=64,
                   warmup_steps=0, total_steps=4 * 2 * 3, max_episodes=0, log_every_s=0.0,
                   checkpoint_every_s=1e9, eval_every_s=1e-9, eval_episodes=1, stop_on="none",
                   fault_balance=0.5, curriculum=True)
  s = runner.run(env, td3, tc, str(tmp_path / "run"), quiet=True, max_time_s=600)
  tr, ts = s["trainer"], s["state"]
  with open(tmp_path / "run" / "metrics.jsonl") as f:
    evals = [r for r in map(__import__("json").loads, f) if r.get("eval")]
  assert len(evals) >= 2
  level = 0.0
  for r in evals:  # the curriculum's level: running max of the fault cases' mean success
    level = max(level, float(np.mean(r["fault_mix"][0]["success"][1:])))
    assert r["fault_mix"][0]["level"] == pytest.approx(level)
  last = evals[-1]["fault_mix"][0]
  w, scale = tr.fault_mix_of(ts)
  share = 0.5 + (0.9 - 0.5) * level
  np.testing.assert_allclose(w[0], fault_mix.weights(fc, np.array(last["success"]), 0.5, share), rtol=1e-5)
  assert scale[0] == pytest.approx(level) and last["onset_scale"] == pytest.approx(level)
  info = ts.env_state.info  # every robot carries its learner's mix
  assert np.ptp(np.asarray(info["fault_weights"]), axis=0).max() == 0.0

  # resume: the mix goes on from the checkpoint (not from the sampler's law, onset scale 1)
  import dataclasses
  s2 = runner.run(env, td3, dataclasses.replace(tc, total_steps=4 * 2 * 5), str(tmp_path / "run"),
                  resume=True, quiet=True, max_time_s=600)
  w2, scale2 = s2["trainer"].fault_mix_of(s2["state"])
  with open(tmp_path / "run" / "metrics.jsonl") as f:
    evals2 = [r for r in map(__import__("json").loads, f) if r.get("eval")][len(evals):]
  assert evals2, "the resumed run evaluated"
  first = evals2[0]["fault_mix"][0]
  expect = max(level, float(np.mean(first["success"][1:])))
  assert first["level"] == pytest.approx(expect) and expect < 1.0  # took up the saved level
