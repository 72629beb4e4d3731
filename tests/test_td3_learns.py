"""End-to-end: TD3 (replay + noise + td3.updates_scan, one jit per iteration) must
learn to park a 1-D point mass at the origin.

Task: state (pos, vel), force a in [-1, 1]; vel += DT * a, pos += DT * vel, with
walls at |pos| = 2 that stop the mass; reward -(pos^2) - 0.01 a^2; episodes of
50 steps ending by truncation (time limit: bootstrapped). 16 robots, Gaussian
exploration (sigma 0.3), 400 iterations of K=5 env steps and G=8 updates of
B=256 (2000 steps per robot = 40 episodes; ~3000 updates); ~10 s on 2 CPU cores.
Evaluated deterministically from 64 start positions evenly spaced in [-1, 1] at rest.

Baselines on that evaluation (computed in the test, in numpy): uniform-random
actions -29.7, zero force -17.2, the best hand-tuned PD controller
a = clip(-8 pos - 4 vel) -2.05. Threshold: recover 85% of the gap from zero
force to PD, i.e. return >= -4.32. Measured: -2.2 .. -2.8 over seeds 0-15;
with the actor gradient sign-flipped, -156.
"""
from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad.agent import replay
from mjx_quad.agent import noise, td3
from mjx_quad.config import TD3Config

DT = 0.1
POS_LIMIT = 2.0
EPISODE_STEPS = 50
NUM_ENVS = 16
ENV_STEPS_PER_ITER = 5  # K
UPDATES_PER_ITER = 8  # G
BATCH = 256  # B
ITERS = 400  # 2000 steps per env = 40 episodes; 32k transitions, 3040 updates
WARMUP_ITERS = 20
EVAL_POS = np.linspace(-1.0, 1.0, 64)
CFG = TD3Config(
    actor_lr=1e-3, critic_lr=1e-3, gamma=0.98, tau=0.005, policy_delay=2,
    actor_hidden=(64, 64), critic_hidden=(64, 64), exploration="gaussian", expl_sigma=0.3,
)


def env_step(pos, vel, a, xp=jnp):
  """Point-mass dynamics and reward, elementwise; walls at +-POS_LIMIT stop the mass."""
  vel = vel + DT * a
  pos = pos + DT * vel
  at_wall = xp.abs(pos) >= POS_LIMIT
  pos = xp.clip(pos, -POS_LIMIT, POS_LIMIT)
  vel = xp.where(at_wall, 0.0 * vel, vel)
  return pos, vel, -(pos**2) - 0.01 * a**2


def numpy_return(policy, rng) -> float:
  pos, vel = EVAL_POS.copy(), np.zeros_like(EVAL_POS)
  ret = np.zeros_like(pos)
  for _ in range(EPISODE_STEPS):
    pos, vel, r = env_step(pos, vel, np.clip(policy(pos, vel, rng), -1.0, 1.0), xp=np)
    ret += r
  return float(ret.mean())


def reset_env(key, n):
  return jax.random.uniform(key, (n,), minval=-1.0, maxval=1.0), jnp.zeros((n,)), jnp.zeros((n,), jnp.int32)


def iteration(carry, it, nets, cfg):
  """K env steps of all robots, one insert, G TD3 updates."""
  state, buf, nstate, (pos, vel, t), key = carry
  key, k_roll, k_sample, k_upd = jax.random.split(key, 4)

  def env_body(c, k):
    nstate, pos, vel, t = c
    k_noise, k_rand, k_reset, k_nreset = jax.random.split(k, 4)
    obs = jnp.stack([pos, vel], -1)
    nstate, eps = noise.sample(nstate, k_noise, cfg)
    act = jnp.clip(nets.actor.apply(state.actor_params, obs) + eps, -1.0, 1.0)
    act = jnp.where(it < WARMUP_ITERS, jax.random.uniform(k_rand, act.shape, minval=-1.0, maxval=1.0), act)
    npos, nvel, r = env_step(pos, vel, act[:, 0])
    t = t + 1
    trunc = t >= EPISODE_STEPS
    tr = replay.Transition(obs=obs, action=act, reward=r, next_obs=jnp.stack([npos, nvel], -1),
                           terminated=jnp.zeros_like(r), truncated=trunc.astype(jnp.float32))
    rpos, rvel, rt = reset_env(k_reset, pos.shape[0])
    pos, vel, t = jnp.where(trunc, rpos, npos), jnp.where(trunc, rvel, nvel), jnp.where(trunc, rt, t)
    nstate = noise.reset(nstate, trunc, k_nreset, cfg)
    return (nstate, pos, vel, t), tr

  (nstate, pos, vel, t), trs = jax.lax.scan(env_body, (nstate, pos, vel, t),
                                            jax.random.split(k_roll, ENV_STEPS_PER_ITER))
  buf = replay.insert(buf, trs)
  batches = replay.sample(buf, k_sample, (UPDATES_PER_ITER, BATCH))
  new_state, metrics = td3.updates_scan(state, batches, k_upd, nets, cfg)
  state = jax.tree.map(lambda new, old: jnp.where(it < WARMUP_ITERS, old, new), new_state, state)
  return (state, buf, nstate, (pos, vel, t), key), metrics


def evaluate(actor, actor_params) -> float:
  pos, vel = jnp.asarray(EVAL_POS, jnp.float32), jnp.zeros(EVAL_POS.shape, jnp.float32)

  def body(c, _):
    pos, vel = c
    a = actor.apply(actor_params, jnp.stack([pos, vel], -1))[:, 0]
    pos, vel, r = env_step(pos, vel, a)
    return (pos, vel), r

  _, rs = jax.lax.scan(body, (pos, vel), None, length=EPISODE_STEPS)
  return float(jnp.mean(jnp.sum(rs, 0)))


def train(seed: int = 0, cfg: TD3Config = CFG):
  nets = td3.make_networks(1, cfg)
  key = jax.random.key(seed)
  k_init, k_noise, k_env, key = jax.random.split(key, 4)
  state = td3.init(k_init, 2, 1, nets, cfg)
  example = replay.Transition(obs=jnp.zeros(2), action=jnp.zeros(1), reward=jnp.zeros(()),
                              next_obs=jnp.zeros(2), terminated=jnp.zeros(()), truncated=jnp.zeros(()))
  buf = replay.init(example, ITERS * ENV_STEPS_PER_ITER * NUM_ENVS)
  carry = (state, buf, noise.init(k_noise, NUM_ENVS, 1, cfg), reset_env(k_env, NUM_ENVS), key)
  step = jax.jit(functools.partial(iteration, nets=nets, cfg=cfg), donate_argnums=0)
  for it in range(ITERS):
    carry, metrics = step(carry, jnp.int32(it))
  return nets, carry[0], metrics


def test_td3_learns_point_mass():
  rng = np.random.default_rng(0)
  random_ret = numpy_return(lambda p, v, r: r.uniform(-1.0, 1.0, p.shape), rng)
  zero_ret = numpy_return(lambda p, v, r: np.zeros_like(p), rng)
  pd_ret = numpy_return(lambda p, v, r: -8.0 * p - 4.0 * v, rng)
  assert random_ret < zero_ret < pd_ret  # sanity of the baselines
  threshold = zero_ret + 0.85 * (pd_ret - zero_ret)

  t0 = time.perf_counter()
  nets, state, metrics = train(seed=0)
  ret = evaluate(nets.actor, state.actor_params)
  elapsed = time.perf_counter() - t0
  print(f"random {random_ret:.2f} zero {zero_ret:.2f} pd {pd_ret:.2f} threshold {threshold:.2f} "
        f"td3 {ret:.2f} ({elapsed:.1f} s, {int(state.num_updates)} updates) metrics "
        f"{ {k: float(v) for k, v in metrics.items()} }")
  assert np.isfinite(float(metrics["critic_loss"]))
  assert ret >= threshold, f"TD3 return {ret:.2f} below threshold {threshold:.2f} (PD {pd_ret:.2f})"
