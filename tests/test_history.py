"""The history observation (fault inference without fault flags): layout in MJX, numpy, ONNX
and native MuJoCo.

With EnvConfig(history=H, observe_fault=False) the observation is the 48 base numbers of this
step followed by the base numbers of the previous H steps, newest first, zeros before the
episode's first step. Checked here against the observations themselves (the history slot k of
step t must equal the base part of step t-1-k), after an auto-reset (zeros again), in the
exported policy.json, through onnxruntime, and in native MuJoCo (closed loop with a policy that
reads the history, against the MJX rollout).
"""
from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eval_fixtures import make_fixture_policy
from mjx_quad import evaluate as ev
from mjx_quad.sim import faults
from mjx_quad.config import EnvConfig
from mjx_quad.sim.auto_reset import AutoReset
from mjx_quad.sim.env import QuadrupedEnv

H = 2
CFG = EnvConfig(fault="FR_knee:free@0.05", observe_fault=False, history=H, episode_steps=3)
BASE = 48


@pytest.fixture(scope="module")
def hist_env():
  return QuadrupedEnv(CFG)


@pytest.mark.slow
def test_history_slots_hold_previous_base_observations_and_reset_to_zero(hist_env):
  env = AutoReset(hist_env)
  assert hist_env.observation_size == BASE * (1 + H)
  assert [t[0] for t in hist_env.obs_layout()][-1] == "history"
  reset = jax.jit(jax.vmap(env.reset))
  step = jax.jit(jax.vmap(env.step))
  state = reset(jax.random.split(jax.random.PRNGKey(0), 2))
  obs = [np.asarray(state.obs)]
  acts = np.random.default_rng(0).uniform(-0.3, 0.3, (3, 2, 12)).astype(np.float32)
  for a in acts:
    state = step(state, jnp.asarray(a))
    obs.append(np.asarray(state.obs))  # after step 3 the 3-step episode truncated: reset obs
  np.testing.assert_array_equal(obs[0][:, BASE:], 0.0)
  np.testing.assert_array_equal(obs[1][:, BASE:2 * BASE], obs[0][:, :BASE])
  np.testing.assert_array_equal(obs[1][:, 2 * BASE:], 0.0)
  np.testing.assert_array_equal(obs[2][:, BASE:2 * BASE], obs[1][:, :BASE])
  np.testing.assert_array_equal(obs[2][:, 2 * BASE:], obs[0][:, :BASE])
  # step 3 ended the episode: the observation is the fresh episode's, history zeros; the
  # bootstrap observation (final_obs) still carries the old episode's history
  assert np.all(np.asarray(state.done) > 0)
  np.testing.assert_array_equal(obs[3][:, BASE:], 0.0)
  final = np.asarray(state.info["final_obs"])
  np.testing.assert_array_equal(final[:, BASE:2 * BASE], obs[2][:, :BASE])
  # the prev_action term of the newest history slot is the action two steps back
  np.testing.assert_allclose(obs[2][:, BASE + 36:BASE + 48], acts[0], atol=1e-7)


@pytest.mark.slow
def test_history_policy_native_mujoco_matches_mjx_and_onnx_matches_numpy(tmp_path):
  path = make_fixture_policy(str(tmp_path / "hist_policy"), env_config=CFG)
  meta = json.load(open(os.path.join(path, "policy.json")))
  assert meta["observation"]["size"] == BASE * (1 + H)
  assert meta["observation"]["history"]["steps"] == H
  assert meta["observation"]["terms"][-1]["name"] == "history"
  assert meta["observation"]["terms"][-1]["offset"] == BASE
  lp = ev.load(path)
  # ONNX == numpy on observations with the history slots far off the normaliser's range
  ort = pytest.importorskip("onnxruntime")
  sess = ort.InferenceSession(os.path.join(path, "actor.onnx"))
  x = np.random.default_rng(1).normal(0.0, 30.0, (5, BASE * (1 + H))).astype(np.float32)
  np.testing.assert_allclose(sess.run(None, {"obs": x})[0], lp.policy(x), atol=1e-5)
  # native MuJoCo builds the same history: closed-loop rollouts agree with MJX
  steps = 12
  keys = ev.start_keys(0, 2)
  fault = ev.stack_faults([faults.parse("FR_knee:free@0.05"), faults.parse("none")])
  m = ev.rollout_mjx(lp, keys, fault, steps, init_noise=0.0)
  n = ev.rollout_native(lp, keys, fault, steps, init_noise=0.0)
  assert np.abs(m["qpos"] - n["qpos"]).max() < 1e-5
  # and the policy really reads the history: zeroing it changes the action
  obs = np.random.default_rng(2).normal(0.0, 1.0, (1, BASE * (1 + H))).astype(np.float32)
  cut = obs.copy()
  cut[:, BASE:] = 0.0
  assert np.abs(lp.policy(obs) - lp.policy(cut)).max() > 1e-4
