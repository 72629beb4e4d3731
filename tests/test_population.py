"""Populations: P learners vmapped in one jit compute what P single runs compute.

Member i of `Trainer(..., members=[Member(seed_i, overrides_i)])` must equal a
single-learner Trainer built with seed_i and overrides_i written into its
configs (same init, same robots, same updates), to float tolerance; and the
per-learner hyperparameters must really act (a different tau gives different
target networks).
"""
from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.agent import hparams
from mjx_quad.train import population, run_dir, trainer as training
from mjx_quad.sim import rewards
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig

TINY = dict(num_envs=4, env_steps_per_iter=2, updates_per_iter=2, batch_size=16, buffer_size=64,
            warmup_steps=8, eval_episodes=1)
# the track reward, so that the kernel widths (nonlinear in the reward) are covered as well
ENV = EnvConfig(fault="FR_knee:free@0.1", episode_steps=6, reward="track")
TD3 = TD3Config(policy_delay=1)
MEMBERS = [training.Member(3), training.Member(7, (("fall_penalty", -5.0), ("speed_weight", 4.0),
                                                  ("lateral_weight", -300.0), ("tau", 0.3),
                                                  ("track_sigma", 0.01), ("lateral_sigma", 0.02)))]
ITERS = 4


def _single(member):
  env, td3 = hparams.apply_to_configs(ENV, TD3, dict(member.overrides))
  trainer = training.Trainer(env, td3, TrainConfig(seed=member.seed, **TINY))
  ts = trainer.initial_state()
  for _ in range(ITERS):
    ts, _ = trainer.iteration(ts)
  return jax.device_get(ts)


@pytest.mark.slow
def test_population_members_equal_single_runs(tmp_path):
  trainer = training.Trainer(ENV, TD3, TrainConfig(**TINY), members=MEMBERS)
  ts = trainer.initial_state()
  # what a GPU run compiles its iteration for beside init (runner.py): the state's every leaf
  shapes = trainer.state_shapes()
  assert jax.tree.structure(shapes) == jax.tree.structure(ts)
  assert [(x.shape, x.dtype) for x in jax.tree.leaves(shapes)] == [(x.shape, x.dtype) for x in jax.tree.leaves(ts)]
  for _ in range(ITERS):
    ts, m = trainer.iteration(ts)
  assert np.shape(m["reward/total"]) == (2,)
  ts = jax.device_get(ts)
  singles = [_single(mb) for mb in MEMBERS]
  for i, single in enumerate(singles):
    member = trainer.member(ts, i)
    for name, a, b in ((n, getattr(member, n), getattr(single, n)) for n in ("agent", "obs_stats", "buffer", "hp")):
      for la, lb in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(la, np.float64), np.asarray(lb, np.float64), rtol=2e-4, atol=2e-5,
                                   err_msg=f"learner {i}: {name}")
    np.testing.assert_array_equal(member.episodes, single.episodes)
    # return(100) (the log, --stop-on return) is each learner's return under its own reward
    assert int(member.recent_count) > 0
    np.testing.assert_allclose(member.recent_returns, single.recent_returns, rtol=2e-4, atol=2e-4,
                               err_msg=f"learner {i}: recent_returns")
  # the two learners really differ (their own seed, tau and fall penalty)
  k0 = np.asarray(singles[0].agent.target_actor_params["params"]["Dense_0"]["kernel"])
  k1 = np.asarray(singles[1].agent.target_actor_params["params"]["Dense_0"]["kernel"])
  assert np.max(np.abs(k0 - k1)) > 1e-3
  assert float(trainer.member(ts, 1).hp.tau) == pytest.approx(0.3)
  # learner 1's exported policy records its own values, in its hparams and in its configs
  run_dir.export_learner(str(tmp_path / "m1"), trainer, run_dir.snapshot(trainer, ts, 1), 1, {})
  meta = json.loads((tmp_path / "m1" / "policy.json").read_text())
  assert meta["hparams"]["track_sigma"] == 0.01 and meta["learner"] == 1 and meta["seed"] == 7
  env = meta["env_config"]
  assert (env["track_sigma"], env["lateral_sigma"], env["fall_penalty"]) == pytest.approx((0.01, 0.02, -5.0))
  assert env["reward_weights"][:2] == pytest.approx([4.0, -300.0]) and meta["td3_config"]["tau"] == pytest.approx(0.3)


def test_parse_sweep_grid_seeds_and_errors(tmp_path):
  ms = population.parse_sweep("tau=0.005,0.1;gamma=0.97,0.99", seeds=3, base_seed=10)
  assert len(ms) == 12
  assert {m.seed for m in ms} == {10, 11, 12}
  assert {dict(m.overrides)["tau"] for m in ms} == {0.005, 0.1}
  f = tmp_path / "s.json"
  f.write_text(json.dumps({"members": [{"tau": 0.2, "seed": 5}, {"critic_lr": 1e-3}], "seeds": 2}))
  ms = population.parse_sweep(str(f))
  assert ms[0] == training.Member(5, (("tau", 0.2),)) and len(ms) == 3
  for bad, msg in (("tauu=0.1", "unknown hyperparameter 'tauu'"), ("tau=2", "tau must be in"),
                   ("tau", "expected name=v1"), ("tau=a", "must be numbers")):
    with pytest.raises(ValueError, match=msg):
      population.parse_sweep(bad)
  with pytest.raises(ValueError, match="--seeds must be >= 1"):
    population.parse_sweep("tau=0.1", seeds=0)


def test_learner_reward_pays_the_learners_own_terms():
  # a step of one robot 2 cm behind the reference path, 1 cm off the line, leaning sideways: what an
  # env configured with the learner's values pays (rewards.track, checked by hand in test_rewards)
  # must be what learner_reward makes of the default env's reward and terms
  x = rewards.RewardInputs(v_x=jnp.float32(0.15), y=jnp.float32(0.01), z=jnp.float32(0.30),
                           pitch=jnp.float32(0.0), prev_action=jnp.zeros(12), x=jnp.float32(0.38),
                           t=jnp.float32(2.0), v_y=jnp.float32(0.1))
  base = EnvConfig(reward="track")
  paid, terms = rewards.track(x, base)
  metrics = dict(terms, fell=jnp.float32(0.0), nonfinite=jnp.float32(0.0))
  config_hp = hparams.defaults(base, TD3)
  assert config_hp["lateral_sigma"] == 0.0 and config_hp["track_sigma"] == 0.05
  for values in ({"track_sigma": 0.01}, {"lateral_sigma": 0.02}, {"track_sigma": 0.01, "lateral_sigma": 0.005},
                 {"speed_weight": 3.0, "sway_weight": -5.0, "offset_weight": -1.0, "lateral_sigma": 0.01}):
    env, _ = hparams.apply_to_configs(base, TD3, values)
    want, _ = rewards.track(x, env)
    got = hparams.learner_reward(paid, metrics, hparams.make(base, TD3, values), config_hp, base.reward_weights[3])
    assert float(got) == pytest.approx(float(want), abs=1e-6), values
    assert abs(float(want) - float(paid)) > 1e-3, values  # the case really moves the reward
  # the kernel by hand: 1-cm kernel in x, 2 cm behind: the incentive 0.0625 * e^-4 instead of * e^-0.16
  got = hparams.learner_reward(paid, metrics, hparams.make(base, TD3, {"track_sigma": 0.01}), config_hp, 25.0)
  assert float(got - paid) == pytest.approx(0.0625 * (np.exp(-4.0) - np.exp(-0.16)), abs=1e-6)
  # the config's own widths: the env's reward exactly; a robot gone non-finite: no kernel change
  same = hparams.learner_reward(paid, metrics, hparams.make(base, TD3), config_hp, 25.0)
  assert float(same) == float(paid)
  broken = dict(metrics, nonfinite=jnp.float32(1.0), r_track=jnp.float32(0.0), r_dx=jnp.float32(0.0))
  hp = hparams.make(base, TD3, {"track_sigma": 0.01})
  assert float(hparams.learner_reward(paid, broken, hp, config_hp, 25.0)) == float(paid)
  # lateral_sigma 0 is EnvConfig's None (x only); bad widths name themselves
  assert hparams.apply_to_configs(EnvConfig(lateral_sigma=0.02), TD3, {"lateral_sigma": 0.0})[0].lateral_sigma is None
  for bad, msg in (("track_sigma=0", "track_sigma must be > 0"), ("lateral_sigma=-0.01", "lateral_sigma must be >= 0"),
                   ("track_sigma=inf", "track_sigma must be finite"), ("lateral_sigma=1e-30", "lateral_sigma must be >= 0.0001")):
    with pytest.raises(ValueError, match=msg):
      population.parse_sweep(bad)
  # a field whose term the reward lacks would change nothing: refused (its config value is fine)
  with pytest.raises(ValueError, match="lateral_sigma = 0.02 has no effect under reward 'seed'"):
    hparams.make(EnvConfig(), TD3, {"lateral_sigma": 0.02})
  with pytest.raises(ValueError, match="sway_weight = -5.0 has no effect under reward 'seed'"):
    hparams.make(EnvConfig(), TD3, {"sway_weight": -5.0})
  assert float(hparams.make(EnvConfig(), TD3, {"track_sigma": 0.05, "speed_weight": 3.0}).speed_weight) == 3.0
  for kw in ({"track_sigma": 1e-30}, {"lateral_sigma": 1e-30}, {"lateral_sigma": float("inf")}):
    with pytest.raises(ValueError, match=f"EnvConfig.{next(iter(kw))} must be >= 0.0001 m and finite"):
      EnvConfig(**kw)


def test_reward_weight_fields_write_their_own_index():
  env = EnvConfig(reward_weights=(1.0, -20.0, -50.0, 25.0))
  assert hparams.defaults(env, TD3)["lateral_weight"] == -20.0
  e, _ = hparams.apply_to_configs(env, TD3, {"lateral_weight": -300.0})
  assert e.reward_weights == (1.0, -300.0, -50.0, 25.0)
  e, _ = hparams.apply_to_configs(env, TD3, {"speed_weight": 5.0, "lateral_weight": -40.0, "tau": 0.2})
  assert e.reward_weights == (5.0, -40.0, -50.0, 25.0)
  assert hparams.apply_to_configs(env, TD3, {"tau": 0.2})[0].reward_weights == env.reward_weights


def test_iqm_and_its_bootstrap_interval_by_hand():
  assert population.iqm([7, 0, 5, 1, 6, 2, 4, 3]) == 3.5  # cut 2 from each end: mean(2, 3, 4, 5)
  assert population.iqm([10, 0, 1, 2, 3]) == 2.0          # n = 5: cut 1 each end: mean(1, 2, 3)
  lo, hi = population.iqm_ci([0.9, 1.0, 0.95, 0.2, 1.0, 0.97], reps=500)
  assert 0.2 <= lo <= population.iqm([0.9, 1.0, 0.95, 0.2, 1.0, 0.97]) <= hi <= 1.0
  assert population.iqm_ci([0.5] * 4) == [0.5, 0.5]
  s = population.spread([0.1, 0.2, 0.3])
  assert "iqm" not in s and s["median"] == 0.2  # too few seeds for an IQM
  s = population.spread([0.1, 0.2, 0.3, 0.4, None])
  assert s["n"] == 4 and s["iqm"] == pytest.approx(0.25) and len(s["iqm_ci95"]) == 2


def test_learner_reward_under_the_onboard_reward_moves_the_terms_sharing_the_weights():
  # K1, K2, K5 of a learner act on the onboard reward's r_vh, r_wz, r_vs (rewards.SHARES_WEIGHT): what
  # an env configured with the learner's values pays must be what learner_reward makes of the default's
  x = rewards.RewardInputs(v_x=jnp.float32(0.1), y=jnp.float32(0.3), z=jnp.float32(0.25),
                           pitch=jnp.float32(0.0), prev_action=jnp.zeros(12), v_fwd=jnp.float32(0.12),
                           v_side=jnp.float32(0.05), w_z=jnp.float32(0.4))
  base = EnvConfig(reward="onboard", reward_weights=(5.0, -0.2, -50.0, 25.0), sway_weight=-1.0)
  paid, terms = rewards.onboard(x, base)
  metrics = dict(terms, fell=jnp.float32(0.0), nonfinite=jnp.float32(0.0))
  config_hp = hparams.defaults(base, TD3)
  for values in ({"lateral_weight": -0.05}, {"speed_weight": 2.0, "sway_weight": 0.0}):
    env, _ = hparams.apply_to_configs(base, TD3, values)
    want, _ = rewards.onboard(x, env)
    got = hparams.learner_reward(paid, metrics, hparams.make(base, TD3, values), config_hp, 25.0)
    assert float(got) == pytest.approx(float(want), abs=1e-6), values
    assert abs(float(want) - float(paid)) > 1e-3, values
  # by hand: K2 -0.2 -> -0.05 on w_z^2 = 0.16 adds 0.15 * 0.16
  got = hparams.learner_reward(paid, metrics, hparams.make(base, TD3, {"lateral_weight": -0.05}), config_hp, 25.0)
  assert float(got - paid) == pytest.approx(0.15 * 0.16, abs=1e-6)
  # the track kernel's widths have no term here: refused
  with pytest.raises(ValueError, match="track_sigma = 0.01 has no effect under reward 'onboard'"):
    hparams.make(base, TD3, {"track_sigma": 0.01})
