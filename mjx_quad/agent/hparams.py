"""Per-learner scalar hyperparameters, carried as arrays so one jit trains many learners.

A population (`Trainer(..., population=P)`) vmaps the whole TD3 state over P
learners; whatever may differ between learners without changing an array shape
lives here, as float32 scalars (shape [] for one learner, [P] for a population),
instead of in the static (hashable) config dataclasses:

  actor_lr, critic_lr         Adam step sizes
  gamma, tau                  discount, Polyak coefficient
  target_noise, target_noise_clip   TD3 target-policy smoothing
  expl_sigma, ou_theta        exploration scale ('ou' / 'gaussian'), OU mean reversion
  sigma_min, sigma_max        'mixed' exploration: per-robot scale range
  fall_penalty                reward added on a fall (replaces EnvConfig.fall_penalty)
  speed_weight                K1 of the seed / track reward's r_v (replaces reward_weights[0])
  lateral_weight              K2 of the seed / track reward's r_yo = y^2 (replaces reward_weights[1])
  sway_weight                 K5 of the track reward's r_vy = v_y^2 (replaces EnvConfig.sway_weight)
                              (the onboard reward: K1, K2, K5 of its r_vh, r_wz, r_vs)
  offset_weight               K6 of the track reward's r_ya = |y| (replaces EnvConfig.offset_weight)
  track_sigma, lateral_sigma  widths of the track reward's path kernel, m (replace EnvConfig's;
                              lateral_sigma 0 = x only, EnvConfig.lateral_sigma None)

Shapes (widths, batch, updates per iteration, robots) and discrete choices
(exploration kind, reward variant) stay in the configs: runs that differ in them
are separate processes.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict, Mapping, Optional

import flax.struct
import jax.numpy as jnp

from mjx_quad.sim import rewards
from mjx_quad.config import MIN_KERNEL_WIDTH_M, EnvConfig, TD3Config

# field -> (config group, config field) it defaults from
SOURCES = {
    "actor_lr": ("td3", "actor_lr"),
    "critic_lr": ("td3", "critic_lr"),
    "gamma": ("td3", "gamma"),
    "tau": ("td3", "tau"),
    "target_noise": ("td3", "target_noise"),
    "target_noise_clip": ("td3", "target_noise_clip"),
    "expl_sigma": ("td3", "expl_sigma"),
    "ou_theta": ("td3", "ou_theta"),
    "sigma_min": ("td3", "sigma_min"),
    "sigma_max": ("td3", "sigma_max"),
    "fall_penalty": ("env", "fall_penalty"),
    "speed_weight": ("env", "reward_weights"),    # its index: REWARD_WEIGHTS
    "lateral_weight": ("env", "reward_weights"),
    "sway_weight": ("env", "sway_weight"),
    "offset_weight": ("env", "offset_weight"),
    "track_sigma": ("env", "track_sigma"),
    "lateral_sigma": ("env", "lateral_sigma"),  # 0.0 <-> EnvConfig's None (x only)
}
# learner field -> its index in EnvConfig.reward_weights
REWARD_WEIGHTS = {"speed_weight": 0, "lateral_weight": 1}
# learner field -> the env metric it multiplies in the reward: a learner's value replaces the env
# config's by adding (learner - config) * metric to each step's reward (a term that the reward
# variant lacks, e.g. r_vy under 'seed', leaves the field without effect)
REWARD_TERMS = {"fall_penalty": "fell", "speed_weight": "r_v", "lateral_weight": "r_yo",
                "sway_weight": "r_vy", "offset_weight": "r_ya"}
# learner fields of the track reward's path kernel, nonlinear in the reward: `learner_reward`
# recomputes the kernel from the squared errors the env reports (metrics r_dx, r_yo)
KERNEL = ("track_sigma", "lateral_sigma")
NAMES = tuple(SOURCES)


@flax.struct.dataclass
class HParams:
  actor_lr: Any
  critic_lr: Any
  gamma: Any
  tau: Any
  target_noise: Any
  target_noise_clip: Any
  expl_sigma: Any
  ou_theta: Any
  sigma_min: Any
  sigma_max: Any
  fall_penalty: Any
  speed_weight: Any
  lateral_weight: Any
  sway_weight: Any
  offset_weight: Any
  track_sigma: Any
  lateral_sigma: Any


def _get(cfg, name: str, field: str) -> float:
  if name in REWARD_WEIGHTS:
    return float(cfg.reward_weights[REWARD_WEIGHTS[name]])
  v = getattr(cfg, field)
  return 0.0 if v is None else float(v)


def defaults(env: EnvConfig, td3: TD3Config) -> Dict[str, float]:
  """The configs' values of every field, as Python floats."""
  groups = {"env": env, "td3": td3}
  return {name: _get(groups[g], name, f) for name, (g, f) in SOURCES.items()}


def validate(name: str, value: float) -> None:
  """One-line error for an unknown field or an out-of-range value."""
  if name not in SOURCES:
    raise ValueError(f"unknown hyperparameter {name!r} (sweepable: {', '.join(NAMES)})")
  v = float(value)
  if name == "tau" and not 0.0 < v <= 1.0:
    raise ValueError(f"tau must be in (0, 1], got {value!r}")
  if name == "gamma" and not 0.0 <= v < 1.0:
    raise ValueError(f"gamma must be in [0, 1), got {value!r}")
  if name in ("actor_lr", "critic_lr", "sigma_min", "sigma_max", "track_sigma") and not v > 0.0:
    raise ValueError(f"{name} must be > 0, got {value!r}")
  if name in KERNEL and 0.0 < v < MIN_KERNEL_WIDTH_M:
    raise ValueError(f"{name} must be >= {MIN_KERNEL_WIDTH_M} m, got {value!r}")
  if name in ("target_noise", "target_noise_clip", "expl_sigma", "ou_theta") and not v >= 0.0:
    raise ValueError(f"{name} must be >= 0, got {value!r}")
  if name == "lateral_sigma" and not v >= 0.0:
    raise ValueError(f"lateral_sigma must be >= 0 (0 = x only), got {value!r}")
  if name in KERNEL and not math.isfinite(v):
    raise ValueError(f"{name} must be finite, got {value!r}")


def inert_term(name: str, env: EnvConfig) -> Optional[str]:
  """The reward term field `name` acts on, if env's reward variant lacks it (so the field has no
  effect there); None when it acts (or is no reward field)."""
  if name not in KERNEL and name not in REWARD_TERMS:
    return None
  term = "r_dx" if name in KERNEL else REWARD_TERMS[name]
  return None if term == "fell" or rewards.weighted_term(term, rewards.term_names(env)) else term


def inert_env_fields(env: EnvConfig) -> Dict[str, str]:
  """{EnvConfig field: the reward term it acts on} for the fields of this module that env's reward
  lacks (under 'seed': the track reward's kernel widths, sway and offset terms)."""
  out = {}
  for name, (group, field) in SOURCES.items():
    term = inert_term(name, env) if group == "env" and field == name else None
    if term is not None:
      out[name] = term
  return out


def make(env: EnvConfig, td3: TD3Config, overrides: Mapping[str, float] = ()) -> HParams:
  """One learner's HParams: the configs' values, with `overrides` (validated) on top."""
  values = defaults(env, td3)
  for name, v in dict(overrides).items():
    validate(name, v)
    term = inert_term(name, env)
    if float(v) != values[name] and term is not None:
      raise ValueError(f"{name} = {v!r} has no effect under reward {env.reward!r} (it acts on the "
                       f"term {term}, which that reward lacks; --reward track has it)")
    values[name] = float(v)
  if values["sigma_min"] > values["sigma_max"]:
    raise ValueError(f"sigma_min {values['sigma_min']} must be <= sigma_max {values['sigma_max']}")
  return HParams(**{k: jnp.float32(v) for k, v in values.items()})


def resolve(td3: TD3Config, hp) -> HParams:
  """`hp`, or the values of `td3` (and EnvConfig's defaults) when hp is None."""
  return make(EnvConfig(), td3) if hp is None else hp


def stack(members) -> HParams:
  """[HParams] -> HParams with a leading member axis on every field."""
  return HParams(**{k: jnp.stack([getattr(m, k) for m in members]) for k in NAMES})


def as_dict(hp: HParams) -> Dict[str, Any]:
  return {k: getattr(hp, k) for k in NAMES}


def apply_to_configs(env: EnvConfig, td3: TD3Config, values: Mapping[str, float]):
  """(EnvConfig, TD3Config) with `values` written into their fields (for export/records)."""
  env_kw = {f: float(values[n]) for n, (g, f) in SOURCES.items() if g == "env" and n in values
            and n not in REWARD_WEIGHTS}
  if env_kw.get("lateral_sigma") == 0.0:
    env_kw["lateral_sigma"] = None
  weights = list(env.reward_weights)
  for n, i in REWARD_WEIGHTS.items():
    if n in values:
      weights[i] = float(values[n])
  if tuple(weights) != tuple(env.reward_weights):
    env_kw["reward_weights"] = tuple(weights)
  td3_kw = {f: float(values[n]) for n, (g, f) in SOURCES.items() if g == "td3" and n in values}
  return dataclasses.replace(env, **env_kw), dataclasses.replace(td3, **td3_kw)


def learner_reward(reward, metrics: Mapping[str, Any], hp: HParams, config_hp: Mapping[str, float],
                   k4: float):
  """The reward a learner with hyperparameters `hp` is paid for a step whose env (configured as
  `config_hp`, `defaults`) paid `reward` and reported `metrics` (its reward terms, per robot).

  Linear terms (REWARD_TERMS) move by (learner - config) * term. The track reward's movement
  incentive K4*r_Km*r_track is paid anew with the learner's kernel widths (KERNEL), from the squared
  path errors r_dx and r_yo; where the widths equal the config's the reward is left exactly as the
  env paid it, and a robot whose physics went non-finite (its terms zeroed) gets no kernel change."""
  for name, term in REWARD_TERMS.items():
    term = rewards.weighted_term(term, metrics)
    if term is not None:
      reward = reward + (getattr(hp, name) - config_hp[name]) * metrics[term]
  if "r_dx" in metrics:
    paid = rewards.path_kernel(metrics["r_dx"], metrics["r_yo"], hp.track_sigma, hp.lateral_sigma)
    delta = k4 * metrics["r_Km"] * (paid - metrics["r_track"])
    same = (hp.track_sigma == config_hp["track_sigma"]) & (hp.lateral_sigma == config_hp["lateral_sigma"])
    broken = metrics.get("nonfinite", jnp.zeros_like(reward)) > 0
    reward = reward + jnp.where(same | broken, 0.0, delta)
  return reward
