"""A Trainer-free policy directory for the evaluation tests (no shipped policy needed).

`make_fixture_policy(path)` exports a freshly initialised TD3 actor with observation
statistics folded in from synthetic data, through the real `export.save_policy`. Its last
layer is scaled down (ACTION_SCALE) so the robot moves around the standing pose instead of
thrashing at the joint limits: a stand-in for a trained gait, not a gait.
"""
from __future__ import annotations

import importlib.util
import os

import jax
import numpy as np

from mjx_quad.deploy import export
from mjx_quad.agent import normalizer
from mjx_quad.agent import td3
from mjx_quad.config import EnvConfig, TD3Config

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = os.path.join(REPO, "policies", "fr_knee_free")
ACTION_SCALE = 0.3
FIXTURE_NOTE = "test fixture: untrained actor"


def make_fixture_policy(path: str, seed: int = 0, env_config: EnvConfig = EnvConfig()) -> str:
  from mjx_quad.sim.env import QuadrupedEnv
  env = QuadrupedEnv(env_config)
  obs_size = env.observation_size
  cfg = TD3Config()
  nets = td3.make_networks(env.action_size, cfg)
  state = td3.init(jax.random.PRNGKey(seed), obs_size, env.action_size, nets, cfg)
  params = jax.device_get(state.actor_params)
  last = sorted(params["params"], key=lambda n: int(n.split("_")[-1]))[-1]
  params["params"][last] = {k: np.asarray(v) * ACTION_SCALE for k, v in params["params"][last].items()}
  rng = np.random.default_rng(seed)
  data = rng.normal(0.0, 0.3, (512, obs_size)).astype(np.float32)
  data[:, 0] += 0.26  # torso height
  stats = jax.device_get(normalizer.update(normalizer.init(obs_size), data))
  export.save_policy(path, params, env=env, obs_stats=stats, td3_config=cfg,
                     extra={"note": FIXTURE_NOTE})
  return path


def random_controller(env, path: str, rng, hidden: int):
  """A deploy Controller on a random one-hidden-layer MLP for env's observation, saved to path."""
  from mjx_quad.deploy.controller import Controller
  sizes = [(env.observation_size, hidden), (hidden, 12)]
  params = {"params": {f"Dense_{i}": {"kernel": rng.normal(0, 0.3, (a, b)).astype(np.float32),
                                      "bias": np.zeros(b, np.float32)} for i, (a, b) in enumerate(sizes)}}
  export.save_policy(path, params, env=env)
  return Controller(path)


def policy_dir(tmp_dir: str) -> str:
  """policies/fr_knee_free if it ships, else a fixture policy written under tmp_dir."""
  if os.path.isfile(os.path.join(SHIPPED, "policy.json")):
    return SHIPPED
  return make_fixture_policy(os.path.join(tmp_dir, "fixture_policy"))


def load_eval_cli(name: str = "eval_cli"):
  """eval.py as a module (it is a script, not part of the package)."""
  spec = importlib.util.spec_from_file_location(name, os.path.join(REPO, "eval.py"))
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod
