"""TD3 against numpy: networks, target, losses, gradients, policy delay, soft updates."""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjx_quad.agent import networks, td3
from mjx_quad.config import TD3Config
from mjx_quad.agent.replay import Transition

OBS, ACT, B = 3, 2, 5
CFG = TD3Config(actor_hidden=(4, 3), critic_hidden=(6,), gamma=0.9, tau=0.1, policy_delay=2,
                target_noise=0.2, target_noise_clip=0.5, actor_lr=1e-2, critic_lr=1e-2)


# ----------------------------------------------------------------------------- numpy reference
def np_mlp(layers, x, out):
  """layers: list of (kernel, bias) in forward order; relu between, `out` after the last."""
  for i, (w, b) in enumerate(layers):
    x = x @ np.asarray(w, np.float64) + np.asarray(b, np.float64)
    x = np.maximum(x, 0.0) if i < len(layers) - 1 else out(x)
  return x


def dense_layers(p):
  return [(p[f"Dense_{i}"]["kernel"], p[f"Dense_{i}"]["bias"]) for i in range(len(p))]


def np_actor(params, obs):
  return np_mlp(dense_layers(params["params"]), obs, np.tanh)


def np_twin(params, obs, act):
  p = params["params"]["critics"]
  x = np.concatenate([obs, act], -1)
  return np.stack([np_mlp([(w[i], b[i]) for w, b in dense_layers(p)], x, lambda z: z)[..., 0] for i in (0, 1)])


# ----------------------------------------------------------------------------- fixtures
def make_batch(seed=0, terminated=None, truncated=None):
  rng = np.random.default_rng(seed)
  f = lambda *s: jnp.asarray(rng.normal(size=s), jnp.float32)
  return Transition(obs=f(B, OBS), action=jnp.clip(f(B, ACT), -1, 1), reward=f(B), next_obs=f(B, OBS),
                    terminated=jnp.asarray(terminated if terminated is not None else np.zeros(B), jnp.float32),
                    truncated=jnp.asarray(truncated if truncated is not None else np.zeros(B), jnp.float32))


# One `Networks` per config and jitted entry points, so tests share compilations.
get_nets = functools.lru_cache(lambda cfg: td3.make_networks(ACT, cfg))
init = jax.jit(td3.init, static_argnums=(1, 2, 3, 4))
update = jax.jit(td3.update, static_argnames=("nets", "cfg"))
target_q = jax.jit(td3.target_q, static_argnums=(0, 5))
critic_loss = jax.jit(td3.critic_loss, static_argnums=1)
critic_loss_grad = jax.jit(jax.grad(lambda p, nets, y, b: td3.critic_loss(p, nets, y, b)[0]), static_argnums=1)
actor_loss = jax.jit(td3.actor_loss, static_argnums=1)
actor_loss_grad = jax.jit(jax.grad(td3.actor_loss), static_argnums=1)


def setup(cfg=CFG, seed=0):
  nets = get_nets(cfg)
  state = init(jax.random.key(seed), OBS, ACT, nets, cfg)
  # Targets distinct from the online nets, so the tests tell them apart.
  other = init(jax.random.key(seed + 100), OBS, ACT, nets, cfg)
  state = state.replace(target_actor_params=other.actor_params, target_critic_params=other.critic_params)
  return nets, state


def tree_allclose(a, b, **kw):
  return all(np.allclose(x, y, **kw) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


# ----------------------------------------------------------------------------- networks
def test_actor_layout_and_hand_set_forward():
  nets, state = setup()
  p = state.actor_params
  assert list(p) == ["params"] and sorted(p["params"]) == ["Dense_0", "Dense_1", "Dense_2"]
  assert [p["params"][f"Dense_{i}"]["kernel"].shape for i in range(3)] == [(OBS, 4), (4, 3), (3, ACT)]
  # Hand-set weights: identity-ish layers give a forward pass computable by hand.
  hand = {"params": {
      "Dense_0": {"kernel": jnp.array([[1.0, 0, 0, -1], [0, 1, 0, 0], [0, 0, 1, 0]]), "bias": jnp.array([0.0, 0, 0, 0.5])},
      "Dense_1": {"kernel": jnp.array([[1.0, 0, 0], [0, 2, 0], [0, 0, 0], [0, 0, 1]]), "bias": jnp.zeros(3)},
      "Dense_2": {"kernel": jnp.array([[1.0, 0], [0, 1], [0, -1]]), "bias": jnp.array([0.0, 0.1])},
  }}
  obs = jnp.array([[1.0, -1.0, 3.0], [-2.0, 0.5, 0.0]])
  # row 0: h0 = relu([1, -1, 3, -0.5]) = [1, 0, 3, 0]; h1 = relu([1, 0, 0]); out = tanh([1, 0.1])
  # row 1: h0 = relu([-2, 0.5, 0, 2.5]) = [0, .5, 0, 2.5]; h1 = [0, 1, 2.5]; out = tanh([0, 1 - 2.5 + .1])
  expected = np.tanh([[1.0, 0.1], [0.0, -1.4]])
  np.testing.assert_allclose(nets.actor.apply(hand, obs), expected, rtol=1e-6)
  # Random init: output in [-1, 1] and equal to the numpy pass over Dense_0..Dense_L.
  o = make_batch().obs
  a = nets.actor.apply(p, o)
  assert np.all(np.abs(a) <= 1.0)
  np.testing.assert_allclose(a, np_actor(p, np.asarray(o)), rtol=1e-5, atol=1e-6)


def test_twin_critic_independent_and_matches_numpy():
  nets, state = setup()
  b = make_batch()
  q = nets.critic.apply(state.critic_params, b.obs, b.action)
  assert q.shape == (2, B)
  np.testing.assert_allclose(q, np_twin(state.critic_params, np.asarray(b.obs), np.asarray(b.action)), rtol=1e-5, atol=1e-6)
  k = state.critic_params["params"]["critics"]["Dense_0"]["kernel"]
  assert k.shape == (2, OBS + ACT, 6) and not np.allclose(k[0], k[1])
  q0 = networks.Critic(CFG.critic_hidden).apply(networks.critic_params_at(state.critic_params, 0), b.obs, b.action)
  np.testing.assert_allclose(q0, q[0], rtol=1e-6)
  # Works on a [G, B] batch too.
  q_gb = nets.critic.apply(state.critic_params, b.obs[None].repeat(3, 0), b.action[None].repeat(3, 0))
  assert q_gb.shape == (2, 3, B)


# ----------------------------------------------------------------------------- target and losses
def np_target(state, batch, noise, cfg):
  s2 = np.asarray(batch.next_obs)
  a2 = np.clip(np_actor(state.target_actor_params, s2) + noise, -1.0, 1.0)
  q2 = np_twin(state.target_critic_params, s2, a2).min(0)
  return np.asarray(batch.reward) + cfg.gamma * (1.0 - np.asarray(batch.terminated)) * q2


def test_target_q_without_noise():
  cfg = dataclasses.replace(CFG, target_noise=0.0)
  nets, state = setup(cfg)
  b = make_batch()
  y = target_q(nets, state.target_actor_params, state.target_critic_params, b, jax.random.key(0), cfg)
  np.testing.assert_allclose(y, np_target(state, b, 0.0, cfg), rtol=1e-5, atol=1e-6)


def test_target_q_with_clipped_noise_from_key():
  cfg = dataclasses.replace(CFG, target_noise=0.6, target_noise_clip=0.5)  # the clip binds often
  nets, state = setup(cfg)
  b = make_batch()
  key = jax.random.key(7)
  eps = np.clip(0.6 * np.asarray(jax.random.normal(key, (B, ACT))), -0.5, 0.5)
  assert np.any(np.abs(eps) == 0.5)
  y = target_q(nets, state.target_actor_params, state.target_critic_params, b, key, cfg)
  np.testing.assert_allclose(y, np_target(state, b, eps, cfg), rtol=1e-5, atol=1e-6)
  y0 = target_q(nets, state.target_actor_params, state.target_critic_params, b, key,
                    dataclasses.replace(cfg, target_noise=0.0))
  assert not np.allclose(y, y0)


def test_terminated_removes_bootstrap_truncated_does_not():
  cfg = dataclasses.replace(CFG, target_noise=0.0)
  nets, state = setup(cfg)
  key = jax.random.key(0)
  tq = lambda b: np.asarray(target_q(nets, state.target_actor_params, state.target_critic_params, b, key, cfg))
  base = make_batch()
  term = make_batch(terminated=[1, 0, 1, 0, 0])
  trunc = make_batch(truncated=[1, 1, 1, 1, 1])
  y, y_term, y_trunc = tq(base), tq(term), tq(trunc)
  r = np.asarray(base.reward)
  np.testing.assert_allclose(y_term[[0, 2]], r[[0, 2]], rtol=1e-6)
  np.testing.assert_allclose(y_term[[1, 3, 4]], y[[1, 3, 4]], rtol=1e-6)
  np.testing.assert_allclose(y_trunc, y, rtol=1e-6)
  assert np.all(np.abs(y - r) > 1e-4)  # the bootstrap term is really there


def test_critic_loss_is_sum_of_two_mses_and_gradient():
  nets, state = setup()
  b = make_batch()
  y = jnp.asarray(np.random.default_rng(3).normal(size=B), jnp.float32)
  loss, aux = critic_loss(state.critic_params, nets, y, b)
  q = np_twin(state.critic_params, np.asarray(b.obs), np.asarray(b.action))
  np.testing.assert_allclose(loss, ((q[0] - y) ** 2).mean() + ((q[1] - y) ** 2).mean(), rtol=1e-5)
  np.testing.assert_allclose(aux["q_mean"], q.mean(), rtol=1e-5, atol=1e-6)
  np.testing.assert_allclose(aux["q1_mean"], q[0].mean(), rtol=1e-5, atol=1e-6)
  # d loss / d (last bias of critic i) = 2 mean(Q_i - y), by hand.
  g = critic_loss_grad(state.critic_params, nets, y, b)
  last = f"Dense_{len(CFG.critic_hidden)}"
  np.testing.assert_allclose(g["params"]["critics"][last]["bias"][:, 0], 2 * (q - np.asarray(y)).mean(1), rtol=1e-4)


def test_actor_loss_is_minus_mean_q1_and_gradient_sign():
  nets, state = setup()
  obs = make_batch().obs
  loss = actor_loss(state.actor_params, nets, state.critic_params, obs)
  o = np.asarray(obs)
  q = np_twin(state.critic_params, o, np_actor(state.actor_params, o))
  np.testing.assert_allclose(loss, -q[0].mean(), rtol=1e-5, atol=1e-6)
  # Central finite difference (numpy, float64) along the last actor bias.
  g = actor_loss_grad(state.actor_params, nets, state.critic_params, obs)
  last = f"Dense_{len(CFG.actor_hidden)}"
  for j in range(ACT):
    def np_loss(delta):
      p = jax.tree.map(np.asarray, state.actor_params)
      p["params"][last]["bias"] = p["params"][last]["bias"].astype(np.float64) + delta * np.eye(ACT)[j]
      return -np_twin(state.critic_params, o, np_actor(p, o))[0].mean()
    fd = (np_loss(1e-4) - np_loss(-1e-4)) / 2e-4
    np.testing.assert_allclose(g["params"][last]["bias"][j], fd, rtol=1e-3, atol=1e-6)
  # The second critic does not enter the actor loss.
  c2 = jax.tree.map(lambda x: x.at[1].multiply(5.0), state.critic_params)
  np.testing.assert_allclose(actor_loss(state.actor_params, nets, c2, obs), loss, rtol=1e-6)


def test_soft_update_numerics():
  t = {"a": jnp.array([1.0, 2.0]), "b": {"c": jnp.array(10.0)}}
  o = {"a": jnp.array([3.0, -2.0]), "b": {"c": jnp.array(0.0)}}
  out = td3.soft_update(t, o, 0.25)
  np.testing.assert_allclose(out["a"], [1.5, 1.0])
  np.testing.assert_allclose(out["b"]["c"], 7.5)
  assert tree_allclose(td3.soft_update(t, o, 1.0), o)


# ----------------------------------------------------------------------------- update
def test_init_targets_are_copies():
  nets = get_nets(CFG)
  s = init(jax.random.key(0), OBS, ACT, nets, CFG)
  assert tree_allclose(s.target_actor_params, s.actor_params, rtol=0, atol=0)
  assert tree_allclose(s.target_critic_params, s.critic_params, rtol=0, atol=0)
  assert int(s.num_updates) == 0 and s.num_updates.dtype == jnp.int32


def test_first_adam_step_moves_last_critic_bias_against_its_gradient():
  nets, state = setup()
  b = make_batch()
  key = jax.random.key(0)
  new, m = update(state, b, key, nets=nets, cfg=CFG)
  eps = np.clip(CFG.target_noise * np.asarray(jax.random.normal(key, (B, ACT))), -CFG.target_noise_clip,
                CFG.target_noise_clip)
  y = np_target(state, b, eps, CFG)
  q = np_twin(state.critic_params, np.asarray(b.obs), np.asarray(b.action))
  np.testing.assert_allclose(m["critic_loss"], ((q - y) ** 2).mean(1).sum(), rtol=1e-5)
  np.testing.assert_allclose(m["target_q_mean"], y.mean(), rtol=1e-5, atol=1e-6)
  last = f"Dense_{len(CFG.critic_hidden)}"
  before = np.asarray(state.critic_params["params"]["critics"][last]["bias"][:, 0])
  after = np.asarray(new.critic_params["params"]["critics"][last]["bias"][:, 0])
  # Adam's first step is -lr * g / (|g| + eps) = -lr * sign(g), with g = 2 mean(Q_i - y).
  np.testing.assert_allclose(after - before, -CFG.critic_lr * np.sign((q - y).mean(1)), rtol=1e-3)


def test_policy_delay_and_target_updates():
  nets, s0 = setup()
  traces = []

  @jax.jit
  def update(state, batch, key):  # counts its traces: one for all four calls
    traces.append(1)
    return td3.update(state, batch, key, nets, CFG)

  keys = jax.random.split(jax.random.key(1), 4)
  s1, m1 = update(s0, make_batch(1), keys[0])
  assert int(s1.num_updates) == 1 and float(m1["actor_updated"]) == 0.0 and float(m1["actor_loss"]) == 0.0
  assert not tree_allclose(s1.critic_params, s0.critic_params)
  assert tree_allclose(s1.actor_params, s0.actor_params, rtol=0, atol=0)
  assert tree_allclose(s1.target_actor_params, s0.target_actor_params, rtol=0, atol=0)
  assert tree_allclose(s1.target_critic_params, s0.target_critic_params, rtol=0, atol=0)

  s2, m2 = update(s1, make_batch(2), keys[1])
  assert int(s2.num_updates) == 2 and float(m2["actor_updated"]) == 1.0
  assert not tree_allclose(s2.actor_params, s1.actor_params)
  # The actor step uses the critic after this update's critic step.
  np.testing.assert_allclose(m2["actor_loss"], actor_loss(s1.actor_params, nets, s2.critic_params, make_batch(2).obs), rtol=1e-5)
  # Both targets moved by exactly tau toward the new online nets.
  tau = CFG.tau
  for tgt_new, tgt_old, online in ((s2.target_actor_params, s1.target_actor_params, s2.actor_params),
                                   (s2.target_critic_params, s1.target_critic_params, s2.critic_params)):
    for n, o, p in zip(jax.tree.leaves(tgt_new), jax.tree.leaves(tgt_old), jax.tree.leaves(online)):
      np.testing.assert_allclose(n, tau * np.asarray(p) + (1 - tau) * np.asarray(o), rtol=1e-5, atol=1e-7)

  s3, m3 = update(s2, make_batch(3), keys[2])
  assert float(m3["actor_updated"]) == 0.0
  assert tree_allclose(s3.actor_params, s2.actor_params, rtol=0, atol=0)
  assert tree_allclose(s3.target_critic_params, s2.target_critic_params, rtol=0, atol=0)
  s4, m4 = update(s3, make_batch(4), keys[3])
  assert float(m4["actor_updated"]) == 1.0 and not tree_allclose(s4.actor_params, s3.actor_params)
  assert len(traces) == 1


def test_updates_scan_equals_sequential_updates_and_averages():
  nets, s0 = setup()
  g = 4
  bs = [make_batch(i) for i in range(g)]
  batches = jax.tree.map(lambda *x: jnp.stack(x), *bs)
  key = jax.random.key(9)
  scan = jax.jit(td3.updates_scan, static_argnames=("nets", "cfg"))
  s_scan, m_scan = scan(s0, batches, key, nets=nets, cfg=CFG)
  s, ms = s0, []
  for b, k in zip(bs, jax.random.split(key, g)):
    s, m = update(s, b, k, nets=nets, cfg=CFG)
    ms.append(m)
  assert int(s_scan.num_updates) == g
  assert tree_allclose(s_scan, s, rtol=1e-5, atol=1e-6)
  np.testing.assert_allclose(m_scan["critic_loss"], np.mean([m["critic_loss"] for m in ms]), rtol=1e-5)
  np.testing.assert_allclose(m_scan["actor_updated"], 0.5)
  # Actor loss averaged over the two actor steps (#2, #4) only.
  np.testing.assert_allclose(m_scan["actor_loss"], (ms[1]["actor_loss"] + ms[3]["actor_loss"]) / 2, rtol=1e-5)
  assert all(v.shape == () and v.dtype == jnp.float32 for v in m_scan.values())


def test_updates_scan_without_cond_is_the_cond_path_over_calls_sizes_delays_and_a_vmap():
  """The unrolled blocks (G a multiple of policy_delay) take the same updates as the cond path
  (`unroll_delay=False`), over two consecutive calls; G = 3 with d = 2 falls back to `update`
  (actor step on #2 only); under vmap over two learners each member is its own run."""
  scan = jax.jit(td3.updates_scan, static_argnames=("nets", "cfg", "unroll_delay"))
  for cfg, g in ((CFG, 4), (dataclasses.replace(CFG, policy_delay=3, actor_avg=0.5), 6),
                 (dataclasses.replace(CFG, policy_delay=1), 2), (CFG, 3)):
    nets, s0 = setup(cfg)
    blocks = [jax.tree.map(lambda *x: jnp.stack(x), *[make_batch(10 * c + i) for i in range(g)]) for c in (0, 1)]
    runs = {}
    for unroll in (True, False):
      s, ms = s0, []
      for c, blk in enumerate(blocks):
        s, m = scan(s, blk, jax.random.key(c), nets=nets, cfg=cfg, unroll_delay=unroll)
        ms.append(m)
      runs[unroll] = (s, ms)
    (s_u, m_u), (s_c, m_c) = runs[True], runs[False]
    assert int(s_u.num_updates) == 2 * g
    assert tree_allclose(s_u, s_c, rtol=1e-5, atol=1e-6), (cfg.policy_delay, g)
    for a, b in zip(m_u, m_c):
      assert a.keys() == b.keys() and list(a) == list(b)
      for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-5, atol=1e-6, err_msg=k)
    want_share = {(2, 4): 0.5, (3, 6): 1 / 3, (1, 2): 1.0, (2, 3): 1 / 3}[(cfg.policy_delay, g)]
    np.testing.assert_allclose(m_u[0]["actor_updated"], want_share)
    assert not tree_allclose(s_u.actor_params, s0.actor_params)
  # vmap over two learners (different batches): member i equals its own single run.
  nets, s0 = setup(CFG)
  blk = [jax.tree.map(lambda *x: jnp.stack(x), *[make_batch(20 * j + i) for i in range(4)]) for j in (0, 1)]
  both = jax.tree.map(lambda *x: jnp.stack(x), *blk)
  states = jax.tree.map(lambda x: jnp.stack([x, x]), s0)
  keys = jax.random.split(jax.random.key(5), 2)
  sv, mv = jax.jit(jax.vmap(lambda s, b, k: td3.updates_scan(s, b, k, nets, CFG)))(states, both, keys)
  for j in (0, 1):
    sj, mj = scan(s0, blk[j], keys[j], nets=nets, cfg=CFG, unroll_delay=False)
    assert tree_allclose(jax.tree.map(lambda x: x[j], sv), sj, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(mv["actor_loss"][j], mj["actor_loss"], rtol=1e-5)


def test_make_networks_learning_rates_clipping_and_policy_delay_one():
  # policy_delay 1: the actor steps on every update. Adam's first step moves every
  # last-layer bias by its learning rate (|g| >> Adam's eps), clipped or not.
  cfg = dataclasses.replace(CFG, policy_delay=1, actor_lr=0.5, critic_lr=0.25, max_grad_norm=1e-3)
  nets, s0 = setup(cfg)
  s1, m = update(s0, make_batch(), jax.random.key(0), nets=nets, cfg=cfg)
  assert float(m["actor_updated"]) == 1.0 and all(np.isfinite(float(v)) for v in m.values())
  # Adam's first moment after one step is (1 - b1) * the clipped gradient: norm 0.1 * 1e-3.
  assert float(m["critic_grad_norm"]) > 1e-2
  adam_state = s1.critic_opt_state[1][0]
  np.testing.assert_allclose(optax.tree.norm(adam_state.mu), 0.1 * 1e-3, rtol=1e-4)
  la, lc = f"Dense_{len(CFG.actor_hidden)}", f"Dense_{len(CFG.critic_hidden)}"
  for lr, new, old in ((0.5, s1.actor_params["params"][la], s0.actor_params["params"][la]),
                       (0.25, s1.critic_params["params"]["critics"][lc], s0.critic_params["params"]["critics"][lc])):
    d = np.abs(np.asarray(new["bias"]) - np.asarray(old["bias"]))
    np.testing.assert_allclose(d, lr, rtol=1e-2)


def test_policy_averaging_tracks_the_actor_and_leaves_learning_alone():
  """actor_avg = a: after each actor step avg = (1 - a) avg + a actor (computed here from the
  online parameters); critic-only steps leave it; the online nets, targets and losses are those
  of the same run without averaging; policy_params is the average (without it: the actor)."""
  a = 0.25
  cfg = dataclasses.replace(CFG, actor_avg=a)
  nets_off, s_off = setup(CFG)
  nets_on, s_on = setup(cfg)
  assert s_off.avg_actor_params is None and td3.policy_params(s_off) is s_off.actor_params
  assert tree_allclose(s_on.avg_actor_params, s_on.actor_params, rtol=0, atol=0)
  want = [np.asarray(x, np.float64) for x in jax.tree.leaves(s_on.actor_params)]
  keys = jax.random.split(jax.random.key(7), 4)
  for i, k in enumerate(keys):
    s_off, m_off = update(s_off, make_batch(10 + i), k, nets=nets_off, cfg=CFG)
    s_on, m_on = update(s_on, make_batch(10 + i), k, nets=nets_on, cfg=cfg)
    for x, y in ((s_on.actor_params, s_off.actor_params), (s_on.critic_params, s_off.critic_params),
                 (s_on.target_actor_params, s_off.target_actor_params)):
      assert tree_allclose(x, y, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(m_on["critic_loss"], m_off["critic_loss"], rtol=1e-6)
    if float(m_on["actor_updated"]):
      want = [(1 - a) * w + a * np.asarray(p, np.float64) for w, p in zip(want, jax.tree.leaves(s_on.actor_params))]
    for got, w in zip(jax.tree.leaves(s_on.avg_actor_params), want):
      np.testing.assert_allclose(got, w, rtol=1e-5, atol=1e-7)
  assert not tree_allclose(s_on.avg_actor_params, s_on.actor_params)  # two actor steps behind it
  assert td3.policy_params(s_on) is s_on.avg_actor_params
