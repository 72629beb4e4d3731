"""The divergence guard (mjx_quad/train/guard.py): a non-finite loss or parameter never reaches a
learner's state; it goes back to its last finite state, is counted, and a run whose every learner
keeps diverging stops with a clear message (that run: tests/test_resume.py, which compiles its
configuration's iteration already)."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.agent import td3
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.train import guard, trainer as training

TINY = dict(num_envs=4, env_steps_per_iter=2, updates_per_iter=2, batch_size=16, buffer_size=64,
            warmup_steps=8, eval_episodes=1)
ENV = EnvConfig(fault="FR_knee:free@0.1", episode_steps=6)


def _agent(seed):
  cfg = TD3Config(actor_hidden=(4,), critic_hidden=(4,))
  return td3.init(jax.random.PRNGKey(seed), 3, 2, td3.make_networks(2, cfg), cfg)


def _leaves_equal(a, b):
  return all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
             for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def _poison(agent):
  """The agent with one critic kernel entry NaN."""
  crit = jax.tree.map(lambda x: x, agent.critic_params)
  leaf = jax.tree.leaves(crit)[0]
  path = jax.tree_util.tree_leaves_with_path(crit)[0][0]
  bad = leaf.at[(0,) * leaf.ndim].set(jnp.nan)
  return agent.replace(critic_params=jax.tree_util.tree_map_with_path(
      lambda p, x: bad if p == path else x, crit))


def test_check_keeps_finite_updates_and_restores_the_last_finite_state():
  old, new = _agent(0), _agent(1)
  g = guard.init(old)
  finite = {"critic_loss": jnp.float32(1.0), "actor_loss": jnp.float32(-2.0)}
  kept, g1, m = guard.check(g, new, finite)
  assert _leaves_equal(kept, new) and _leaves_equal(g1.last_finite, new)
  assert (int(g1.restores), int(g1.streak), int(g1.worst), int(m["guard/restored"])) == (0, 0, 0, 0)
  # a NaN parameter: the state goes back to the last finite one (new), counted
  kept, g2, m = guard.check(g1, _poison(_agent(2)), finite)
  assert _leaves_equal(kept, new) and _leaves_equal(g2.last_finite, new)
  assert (int(g2.restores), int(g2.streak), int(g2.worst), int(m["guard/restored"])) == (1, 1, 1, 1)
  # finite parameters but an infinite loss: also dropped, the second in a row
  kept, g3, m = guard.check(g2, _agent(3), {"critic_loss": jnp.float32(np.inf), "actor_loss": jnp.float32(0)})
  assert _leaves_equal(kept, new)
  assert (int(g3.restores), int(g3.streak), int(g3.worst)) == (2, 2, 2)
  # a finite iteration ends the streak; the longest streak is kept
  kept, g4, m = guard.check(g3, _agent(4), finite)
  assert _leaves_equal(kept, _agent(4))
  assert (int(g4.restores), int(g4.streak), int(g4.worst), int(m["guard/worst_streak"])) == (2, 0, 2, 2)


def test_check_under_vmap_touches_only_the_member_that_diverged():
  stack = lambda xs: jax.tree.map(lambda *v: jnp.stack(v), *xs)
  old = stack([_agent(i) for i in range(3)])
  new_members = [_agent(10), _poison(_agent(11)), _agent(12)]
  losses = {"critic_loss": jnp.ones(3), "actor_loss": jnp.ones(3)}
  kept, g, m = jax.jit(jax.vmap(guard.check))(
      jax.vmap(guard.init)(old), stack(new_members), losses)
  for i, want in ((0, new_members[0]), (1, _agent(1)), (2, new_members[2])):
    assert _leaves_equal(jax.tree.map(lambda x: x[i], kept), want), i
  assert np.asarray(m["guard/restored"]).tolist() == [0, 1, 0]


def test_report_says_who_was_restored_and_stops_when_every_learner_diverged():
  rec = {"guard/restores": [0.0, 7.0, 0.0], "guard/streak": [0.0, 1.0, 0.0], "guard/worst_streak": [0.0, 5.0, 0.0]}
  line, stop, seen = guard.report(rec, [], 5)
  assert "learner 1 went back to its last finite state" in line and stop is None and seen == [0, 7, 0]
  assert "diverged (5 in a row): learner 1, the run goes on until every learner has" in line
  assert guard.report(rec, seen, 5)[0] is None  # nothing new since
  # one learner whose longest streak reached K (even if its streak has ended since): the run stops
  line, stop, _ = guard.report({"guard/restores": 5.0, "guard/streak": 0.0, "guard/worst_streak": 5.0}, [], 5)
  assert "the learner went back" in line and stop.startswith("diverged: 5 restores in a row")
  assert guard.report({"guard/restores": 4.0, "guard/streak": 4.0, "guard/worst_streak": 4.0}, [], 5)[1] is None


@pytest.mark.slow
def test_nan_in_one_members_critic_leaves_the_others_bit_identical():
  """A population of 3; member 1's critic gets a NaN after iteration 3. It goes back to its state
  after iteration 3 and trains on; members 0 and 2 end bit-identical to the run without it."""
  tr = training.Trainer(ENV, TD3Config(), TrainConfig(**TINY),
                        members=[training.Member(s) for s in (1, 2, 3)])
  ts = tr.initial_state()
  for _ in range(3):
    ts, _ = tr.iteration(ts)
  saved = jax.device_get(ts)
  before = jax.tree.map(lambda x: np.asarray(x)[1], saved.agent)

  def run(inject: bool):
    s = jax.tree.map(jnp.asarray, saved)
    if inject:
      crit = s.agent.critic_params
      leaf = jax.tree.leaves(crit)[0]
      s = s.replace(agent=s.agent.replace(critic_params=jax.tree.map(
          lambda x: x.at[1].set(jnp.nan) if x is leaf else x, crit)))
    records = []
    for _ in range(3):
      s, m = tr.iteration(s)
      records.append(jax.device_get(m))
    return jax.device_get(s), records

  clean, rec_clean = run(False)
  hit, rec_hit = run(True)
  assert tr.num_traces == 1  # one compiled iteration served both runs
  assert np.asarray(rec_hit[0]["guard/restored"]).tolist() == [0, 1, 0]
  assert np.asarray(rec_hit[-1]["guard/restores"]).tolist() == [0, 1, 0]
  assert np.asarray(rec_hit[-1]["guard/streak"]).tolist() == [0, 0, 0]  # it trained on after
  assert np.asarray(rec_clean[-1]["guard/restores"]).tolist() == [0, 0, 0]
  for i in (0, 2):
    for field in ("agent", "obs_stats", "buffer", "rng"):
      assert _leaves_equal(jax.tree.map(lambda x: np.asarray(x)[i], getattr(hit, field)),
                           jax.tree.map(lambda x: np.asarray(x)[i], getattr(clean, field))), (i, field)
  hit1 = jax.tree.map(lambda x: np.asarray(x)[1], hit.agent)
  assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(hit1) if np.issubdtype(x.dtype, np.floating))
  # the update after the injection was dropped (the agent went back to its state after iteration
  # 3, num_updates included); the next two iterations trained on from there
  assert int(hit1.num_updates) == int(before.num_updates) + 2 * TINY["updates_per_iter"]
  assert int(jax.tree.map(lambda x: np.asarray(x)[0], clean.agent).num_updates) == int(before.num_updates) + 6
