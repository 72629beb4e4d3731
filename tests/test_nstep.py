"""n-step critic targets (`TD3Config.n_step`, `--n-step`) through the trainer: the minibatches the
trainer samples from its shard rings are each robot's own next steps, summed under the LEARNER's
gamma (not the config's), cut at falls and time limits. Checked against returns walked by hand
over a made-up history whose observations name (robot, step)."""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.train import iteration as collect_learn, trainer as training
from mjx_quad.agent import replay
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from nstep_reference import history, nstep_return


@pytest.mark.parametrize("shards", [1, 2])
def test_trainer_samples_each_robots_own_next_steps_under_its_learners_gamma(shards):
  N, T, n, cap = 8, 14, 3, 48                    # 8 robots, 4 per shard ring when sharded
  tr = training.Trainer(EnvConfig(fault="FR_knee:free"), TD3Config(n_step=n, gamma=0.99),
                        TrainConfig(num_envs=N, batch_size=64, updates_per_iter=2, buffer_size=cap * shards,
                                    warmup_steps=0), num_shards=shards)
  hp = dataclasses.replace(tr.hp, gamma=jnp.float32(0.5))  # the learner's own, not the config's 0.99
  reward, term, trunc = history(N, T)
  buf = jax.vmap(lambda _: replay.init(tr._example_transition(), cap))(jnp.arange(shards))
  D = tr.obs_size
  for t in range(T):
    obs = np.zeros((N, D), np.float32)
    obs[:, 0], obs[:, 1] = np.arange(N), t
    nxt = obs.copy()
    nxt[:, 1] += 0.5
    trans = replay.Transition(obs=obs, action=np.zeros((N, tr.action_size), np.float32), reward=reward[t],
                              next_obs=nxt, terminated=term[t], truncated=trunc[t])
    trans = jax.tree.map(lambda x: jnp.asarray(x).reshape((shards, -1) + x.shape[1:]), trans)
    buf = jax.vmap(replay.insert)(buf, trans)
  b = jax.jit(functools.partial(collect_learn.sample, tr))(buf, hp, jax.random.PRNGKey(1))
  assert b.obs.shape == (2, 64, D) and b.steps.shape == (2, 64)
  obs, steps = np.asarray(b.obs).reshape(-1, D), np.asarray(b.steps).reshape(-1)
  got, nxt = np.asarray(b.reward).reshape(-1), np.asarray(b.next_obs).reshape(-1, D)
  for i in range(obs.shape[0]):
    r, t = int(obs[i, 0]), int(obs[i, 1])
    want, k = nstep_return(reward, term, trunc, r, t, n, 0.5)
    assert steps[i] == k, (r, t)
    np.testing.assert_allclose(got[i], want, rtol=1e-5, atol=1e-6)
    assert nxt[i, 0] == r and nxt[i, 1] == t + k - 1 + 0.5
  assert len({(int(o[0]), int(o[1])) for o in obs}) > 30


def test_n_step_must_be_a_positive_integer():
  for bad in (0, -1, 1.5, True):
    with pytest.raises(ValueError, match="n_step"):
      TD3Config(n_step=bad)


@pytest.mark.slow
def test_training_iterations_run_with_n_step_targets():
  """The whole jitted iteration with 3-step targets (episodes of 6 steps, so cuts happen): the
  critic learns something finite and the replay holds what the robots did."""
  tr = training.Trainer(EnvConfig(fault="FR_knee:free@0.1", episode_steps=6), TD3Config(n_step=3),
                        TrainConfig(num_envs=4, env_steps_per_iter=2, updates_per_iter=2, batch_size=16,
                                    buffer_size=64, warmup_steps=8))
  ts = tr.init(jax.random.PRNGKey(0))
  for _ in range(6):
    ts, m = tr.iteration(ts)
  m = jax.device_get(m)
  assert np.isfinite(m["td3/critic_loss"]) and m["td3/critic_loss"] > 0
  assert int(ts.buffer.size[0]) == 6 * 2 * 4 and int(ts.episodes) >= 4
