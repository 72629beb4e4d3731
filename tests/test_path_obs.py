"""The path-error observation (`EnvConfig.observe_path`): x - v_target*t, the quantity the
`track` reward pays for, as the last observation term, in MJX and in native MuJoCo.

Checked against the robot's own state with time counted by hand (k control steps of 25 ms, not
the simulator's clock), and closed loop: an exported policy that reads the term gives the same
trajectory in native MuJoCo (float64, written from policy.json) as in MJX.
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
from mjx_quad.sim.env import QuadrupedEnv

V = 0.3  # not the default 0.2: the term must use the configured target speed
CFG = EnvConfig(fault="FR_knee:free@0.05", reward="track", observe_path=True, target_speed=V,
                episode_steps=20)


@pytest.mark.slow
def test_path_error_is_x_minus_target_path_in_mjx_and_native(tmp_path):
  env = QuadrupedEnv(CFG)
  names = [t[0] for t in env.obs_layout()]
  assert names[-1] == "path_error" and env.observation_size == 48 + 24 + 1
  assert QuadrupedEnv(EnvConfig()).observation_size == 48 + 24  # off by default
  step = jax.jit(jax.vmap(env.step))
  state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
  np.testing.assert_allclose(np.asarray(state.obs[:, -1]), np.asarray(state.pipeline_state.qpos[:, 0]),
                             atol=1e-7)  # t = 0
  acts = np.random.default_rng(0).uniform(-0.5, 0.5, (6, 2, 12)).astype(np.float32)
  for k, a in enumerate(acts, start=1):
    state = step(state, jnp.asarray(a))
    x = np.asarray(state.pipeline_state.qpos[:, 0], np.float64)
    np.testing.assert_allclose(np.asarray(state.obs[:, -1]), x - V * k * 0.025, atol=2e-5)
    # the track reward's sway term reads the torso's lateral world velocity (free joint qvel[1])
    vy = np.asarray(state.pipeline_state.qvel[:, 1], np.float64)
    np.testing.assert_allclose(np.asarray(state.metrics["r_vy"]), vy ** 2, rtol=1e-5, atol=1e-12)
    # and its offset term the torso's lateral world position (free joint qpos[1])
    y = np.asarray(state.pipeline_state.qpos[:, 1], np.float64)
    np.testing.assert_allclose(np.asarray(state.metrics["r_ya"]), np.abs(y), rtol=1e-5, atol=1e-12)
  assert np.all(np.asarray(state.obs[:, -1]) < -0.03)  # 0.15 s on a 0.3 m/s path: 45 mm behind it

  path = make_fixture_policy(str(tmp_path / "path_policy"), env_config=CFG)
  meta = json.load(open(os.path.join(path, "policy.json")))
  term = meta["observation"]["terms"][-1]
  assert term["name"] == "path_error" and term["offset"] == 72 and term["size"] == 1
  lp = ev.load(path)
  obs = np.random.default_rng(2).normal(0.0, 0.3, (1, 73)).astype(np.float32)
  moved = obs.copy()
  moved[:, -1] += 0.5
  assert np.abs(lp.policy(obs) - lp.policy(moved)).max() > 1e-4  # the policy reads the term
  keys = ev.start_keys(0, 2)
  fault = ev.stack_faults([faults.parse("FR_knee:free@0.05"), faults.parse("none")])
  m = ev.rollout_mjx(lp, keys, fault, 12, init_noise=0.0)
  n = ev.rollout_native(lp, keys, fault, 12, init_noise=0.0)
  assert np.abs(m["qpos"] - n["qpos"]).max() < 1e-5
