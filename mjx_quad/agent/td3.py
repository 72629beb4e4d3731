"""TD3 (Fujimoto et al., 2018) as pure functions over an explicit `TD3State`.

Each `update` takes one critic step on the clipped double-Q target; every
`cfg.policy_delay`-th update (counted by `num_updates` after increment, so
updates #d, #2d, ...) also takes one actor step on -Q_1 and moves BOTH targets
by Polyak averaging. Observations arrive already normalised.

Policy averaging (`cfg.actor_avg` > 0): the state also keeps an exponential moving
average of the actor's parameters, avg <- (1 - a) avg + a actor after every actor step.
It takes no part in learning (targets and exploration use the online actor); it is the
policy that is evaluated and exported (`policy_params`), because the online actor's
gait swings from eval to eval while its average moves slowly.

`nets` and `cfg` are static: jit with `static_argnames=("nets", "cfg")` or
close over them with `functools.partial`. `nets` hashes by identity of its
optax closures, so build it once per run. The scalar hyperparameters (learning
rates, gamma, tau, target noise) are read from `hp` (`mjx_quad.agent.hparams.HParams`,
traced arrays, so a population vmaps over them); `hp=None` takes `cfg`'s values.
"""
from __future__ import annotations

from typing import Any, NamedTuple, Optional

import flax.struct
import jax
import jax.numpy as jnp
import optax

from mjx_quad.agent import hparams
from mjx_quad.agent.networks import Actor, Critic, TwinCritic, critic_params_at
from mjx_quad.config import TD3Config
from mjx_quad.agent.replay import Transition

Params = Any

# Metrics that only exist on actor steps: averaged over those steps only.
_ACTOR_METRICS = ("actor_loss", "actor_grad_norm")


@flax.struct.dataclass
class TD3State:
  """Online and target parameters (flax variable dicts), Adam states, update count."""
  actor_params: Params
  critic_params: Params
  target_actor_params: Params
  target_critic_params: Params
  actor_opt_state: optax.OptState
  critic_opt_state: optax.OptState
  num_updates: jax.Array  # int32 scalar: critic steps taken
  avg_actor_params: Params = None  # EMA of actor_params (cfg.actor_avg > 0), else None


def policy_params(state: TD3State) -> Params:
  """The actor parameters to evaluate and export: the average if kept, else the online actor."""
  return state.actor_params if state.avg_actor_params is None else state.avg_actor_params


class Networks(NamedTuple):
  """The static half of the agent: modules and optimisers (no arrays)."""
  actor: Actor
  critic: TwinCritic
  actor_opt: optax.GradientTransformation
  critic_opt: optax.GradientTransformation


def _optimizer(max_grad_norm: float | None) -> optax.GradientTransformation:
  """Adam's descent direction (-m/sqrt(v), state laid out as optax.adam's); the step size is
  applied by `_step` from the traced `hp`, so learners of a population can differ in it."""
  adam_direction = optax.chain(optax.scale_by_adam(), optax.scale(-1.0))
  if max_grad_norm is None:
    return adam_direction
  return optax.chain(optax.clip_by_global_norm(max_grad_norm), adam_direction)


def _step(opt: optax.GradientTransformation, grads, opt_state, params, lr):
  direction, opt_state = opt.update(grads, opt_state, params)
  return optax.apply_updates(params, jax.tree.map(lambda u: lr * u, direction)), opt_state


def make_networks(action_dim: int, cfg: TD3Config, actor_input_dim: Optional[int] = None) -> Networks:
  """Actor/twin critic of `cfg`'s widths; Adam, after global-norm clipping if `cfg.max_grad_norm`.
  actor_input_dim: the actor reads only the first this-many observation numbers (an asymmetric
  critic sees them all)."""
  return Networks(
      actor=Actor(hidden=tuple(cfg.actor_hidden), action_dim=action_dim, dtype=jnp.dtype(cfg.compute_dtype),
                  input_dim=actor_input_dim),
      critic=TwinCritic(hidden=tuple(cfg.critic_hidden), layer_norm=cfg.critic_layer_norm,
                        dtype=jnp.dtype(cfg.compute_dtype)),
      actor_opt=_optimizer(cfg.max_grad_norm),
      critic_opt=_optimizer(cfg.max_grad_norm),
  )



def init(key: jax.Array, obs_dim: int, action_dim: int, nets: Networks, cfg: TD3Config) -> TD3State:
  """Fresh parameters and optimiser states; targets (and the average) are copies of the online nets."""
  k_actor, k_critic = jax.random.split(key)
  obs = jnp.zeros((1, obs_dim), jnp.float32)
  act = jnp.zeros((1, action_dim), jnp.float32)
  actor_params = nets.actor.init(k_actor, obs)
  critic_params = nets.critic.init(k_critic, obs, act)
  return TD3State(
      actor_params=actor_params,
      critic_params=critic_params,
      # Distinct buffers, so the state can be donated to a jitted update.
      target_actor_params=jax.tree.map(jnp.copy, actor_params),
      target_critic_params=jax.tree.map(jnp.copy, critic_params),
      actor_opt_state=nets.actor_opt.init(actor_params),
      critic_opt_state=nets.critic_opt.init(critic_params),
      num_updates=jnp.int32(0),
      avg_actor_params=jax.tree.map(jnp.copy, actor_params) if cfg.actor_avg > 0 else None,
  )


def target_q(nets: Networks, target_actor_params: Params, target_critic_params: Params,
             batch: Transition, key: jax.Array, cfg: TD3Config, hp=None) -> jax.Array:
  """y = r + gamma^k * (1 - terminated) * min_i Q'_i(s', a'), gradient stopped.

  a' = clip(pi'(s') + clip(target_noise * N(0, 1), -c, c), -1, 1), with the
  normal drawn as `jax.random.normal(key, batch.action.shape)`. Truncation
  does not stop the bootstrap. k = 1, or `batch.steps` for an n-step sample
  (`replay.sample_nstep`: r is then the discounted sum of k rewards).
  """
  hp = hparams.resolve(cfg, hp)
  noise = hp.target_noise * jax.random.normal(key, batch.action.shape, batch.action.dtype)
  noise = jnp.clip(noise, -hp.target_noise_clip, hp.target_noise_clip)
  next_action = jnp.clip(nets.actor.apply(target_actor_params, batch.next_obs) + noise, -1.0, 1.0)
  next_q = jnp.min(nets.critic.apply(target_critic_params, batch.next_obs, next_action), axis=0)
  discount = hp.gamma if batch.steps is None else hp.gamma ** batch.steps
  y = batch.reward + discount * (1.0 - batch.terminated) * next_q
  return jax.lax.stop_gradient(y)


def critic_loss(critic_params: Params, nets: Networks, y: jax.Array,
                batch: Transition) -> tuple[jax.Array, dict[str, jax.Array]]:
  """SUM over the two critics of mean_batch (Q_i(s, a) - y)^2 (as the TD3 paper and CleanRL)."""
  q = nets.critic.apply(critic_params, batch.obs, batch.action)  # [2, ...]
  per_critic = jnp.mean(jnp.square(q - y[None]), axis=tuple(range(1, q.ndim)))
  loss = jnp.sum(per_critic)
  return loss, {"q_mean": jnp.mean(q), "q1_mean": jnp.mean(q[0]), "q2_mean": jnp.mean(q[1])}


def actor_loss(actor_params: Params, nets: Networks, critic_params: Params, obs: jax.Array) -> jax.Array:
  """-mean Q_1(s, pi(s)); only the first critic is evaluated."""
  action = nets.actor.apply(actor_params, obs)
  q1 = Critic(hidden=nets.critic.hidden, layer_norm=nets.critic.layer_norm, dtype=nets.critic.dtype).apply(critic_params_at(critic_params, 0), obs, action)
  return -jnp.mean(q1)


def soft_update(target: Params, online: Params, tau: float) -> Params:
  """tau * online + (1 - tau) * target, leaf by leaf."""
  return jax.tree.map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


def _critic_step(state: TD3State, batch: Transition, key: jax.Array, nets: Networks, cfg: TD3Config,
                 hp) -> tuple[TD3State, dict[str, jax.Array]]:
  """The critic half of `update`: one Adam step on the twin critics, `num_updates` + 1."""
  y = target_q(nets, state.target_actor_params, state.target_critic_params, batch, key, cfg, hp)
  (c_loss, aux), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic_params, nets, y, batch)
  critic_params, critic_opt_state = _step(nets.critic_opt, c_grads, state.critic_opt_state,
                                          state.critic_params, hp.critic_lr)
  state = state.replace(critic_params=critic_params, critic_opt_state=critic_opt_state,
                        num_updates=state.num_updates + 1)
  return state, {"critic_loss": c_loss, "target_q_mean": jnp.mean(y),
                 "critic_grad_norm": optax.tree.norm(c_grads), **aux}


def _actor_step(state: TD3State, obs: jax.Array, nets: Networks, cfg: TD3Config,
                hp) -> tuple[TD3State, tuple[jax.Array, jax.Array]]:
  """The delayed half of `update`: one actor step on -Q_1 of the current critic, then both
  targets (and the average) move. Returns the state and (actor loss, actor grad norm)."""
  a_loss, a_grads = jax.value_and_grad(actor_loss)(state.actor_params, nets, state.critic_params, obs)
  actor_params, actor_opt_state = _step(nets.actor_opt, a_grads, state.actor_opt_state, state.actor_params,
                                        hp.actor_lr)
  avg = state.avg_actor_params
  if avg is not None:
    avg = soft_update(avg, actor_params, cfg.actor_avg)
  state = state.replace(actor_params=actor_params, actor_opt_state=actor_opt_state,
                        target_actor_params=soft_update(state.target_actor_params, actor_params, hp.tau),
                        target_critic_params=soft_update(state.target_critic_params, state.critic_params, hp.tau),
                        avg_actor_params=avg)
  return state, (a_loss, optax.tree.norm(a_grads))


def _metrics(critic_m, a_loss, a_norm, did) -> dict[str, jax.Array]:
  c = dict(critic_m)
  m = {"critic_loss": c.pop("critic_loss"), "actor_loss": a_loss, "actor_updated": did,
       "target_q_mean": c.pop("target_q_mean"), "critic_grad_norm": c.pop("critic_grad_norm"),
       "actor_grad_norm": a_norm, **c}  # the order the logs show
  return jax.tree.map(lambda v: jnp.asarray(v, jnp.float32), m)


def update(state: TD3State, batch: Transition, key: jax.Array, nets: Networks,
           cfg: TD3Config, hp=None) -> tuple[TD3State, dict[str, jax.Array]]:
  """One critic step; on every `policy_delay`-th call also an actor step and target updates.

  The actor step uses the freshly updated critic. Metrics are float32 scalars;
  `actor_loss`/`actor_grad_norm` are 0 and `actor_updated` is 0 on critic-only steps.
  """
  hp = hparams.resolve(cfg, hp)
  state, critic_m = _critic_step(state, batch, key, nets, cfg, hp)
  zero = jnp.float32(0.0)

  # Only the fields the actor step writes go through the cond (the critic's stay outside).
  def actor(parts):
    s, (a_loss, a_norm) = _actor_step(state.replace(**parts), batch.obs, nets, cfg, hp)
    return {k: getattr(s, k) for k in parts}, (a_loss, a_norm, jnp.float32(1.0))

  def skip(parts):
    return parts, (zero, zero, zero)

  parts = {k: getattr(state, k) for k in ("actor_params", "actor_opt_state", "target_actor_params",
                                          "target_critic_params", "avg_actor_params")}
  parts, (a_loss, a_norm, did) = jax.lax.cond(state.num_updates % cfg.policy_delay == 0, actor, skip, parts)
  return state.replace(**parts), _metrics(critic_m, a_loss, a_norm, did)


def updates_scan(state: TD3State, batches: Transition, key: jax.Array, nets: Networks,
                 cfg: TD3Config, hp=None, unroll_delay: bool = True) -> tuple[TD3State, dict[str, jax.Array]]:
  """`update` over the leading axis G of `batches` ([G, B, ...]) with `lax.scan`.

  Metrics are means over the G updates; actor metrics are means over the actor
  steps among them (0 if none); `actor_updated` is the share of actor steps.

  With `unroll_delay` and G a multiple of d = `policy_delay`, the scan runs over G/d blocks
  of d critic steps followed by one actor step, written out without `lax.cond`: the same
  updates as `update`'s whenever `state.num_updates` is a multiple of d on entry (the
  trainer's blocks of G from 0 are), and under a population's `vmap`, where a batched
  `cond` becomes a `select` that computes the actor step on every update, only G/d actor
  steps are computed. Otherwise (or with `unroll_delay=False`) each step is `update`.
  """
  num = jax.tree.leaves(batches)[0].shape[0]
  keys = jax.random.split(key, num)
  d = cfg.policy_delay
  if unroll_delay and num % d == 0:
    hp_r = hparams.resolve(cfg, hp)

    def block(s, xs):
      blk, ks = xs
      ms = []
      for i in range(d):
        s, m = _critic_step(s, jax.tree.map(lambda x: x[i], blk), ks[i], nets, cfg, hp_r)
        ms.append(m)
      s, (a_loss, a_norm) = _actor_step(s, blk.obs[d - 1], nets, cfg, hp_r)
      zero, one = jnp.float32(0.0), jnp.float32(1.0)
      ms = [_metrics(m, *((a_loss, a_norm, one) if i == d - 1 else (zero, zero, zero)))
            for i, m in enumerate(ms)]
      return s, jax.tree.map(lambda *v: jnp.stack(v), *ms)

    split = lambda x: x.reshape((num // d, d) + x.shape[1:])
    state, m = jax.lax.scan(block, state, (jax.tree.map(split, batches), split(keys)))
    m = jax.tree.map(lambda v: v.reshape((num,) + v.shape[2:]), m)
  else:
    def body(s, xs):
      batch, k = xs
      return update(s, batch, k, nets, cfg, hp)

    state, m = jax.lax.scan(body, state, (batches, keys))
  actor_steps = jnp.sum(m["actor_updated"])
  out = {}
  for name, v in m.items():
    if name in _ACTOR_METRICS:
      out[name] = jnp.sum(v * m["actor_updated"]) / jnp.maximum(actor_steps, 1.0)
    else:
      out[name] = jnp.mean(v)
  return state, out
