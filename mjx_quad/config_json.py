"""The configs <-> JSON: what a run directory's config.json and a policy's policy.json hold
(`to_jsonable`, `configs_dict`) and how they are read back (`*_config_from_dict`: lists back to
tuples, retired fields dropped, unknown fields an error). Beside `config.py`, whose dataclasses
it serialises; loaders never unpickle.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Dict

import numpy as np

from mjx_quad.config import CommandConfig, DRConfig, EnvConfig, FaultConfig, TD3Config, TrainConfig


def to_jsonable(x):
  """Config dataclasses (and numpy values, lists, dicts of them) -> plain JSON types (NaN -> None)."""
  if dataclasses.is_dataclass(x):
    return {k: to_jsonable(v) for k, v in dataclasses.asdict(x).items()}
  if isinstance(x, dict):
    return {k: to_jsonable(v) for k, v in x.items()}
  if isinstance(x, (list, tuple)):
    return [to_jsonable(v) for v in x]
  if isinstance(x, np.ndarray):
    return x.tolist()
  if isinstance(x, (np.floating, np.integer, np.bool_)):
    x = x.item()
  if isinstance(x, float) and x != x:
    return None
  return x


def configs_dict(env: "EnvConfig", td3: "TD3Config", train: "TrainConfig") -> Dict[str, Any]:
  """The three configs as the JSON dict a run directory's config.json holds."""
  return {"env": to_jsonable(env), "td3": to_jsonable(td3), "train": to_jsonable(train)}


# Fields that older config.json / policy.json files hold and that never had an effect: dropped on
# load. EnvConfig.lock_kp / lock_kd were documented as the brake's gains, but the brake is the
# joint equality's solref/solimp in the MJCF (models/quadruped.xml, class "lock"), its one place.
_RETIRED = {"EnvConfig": ("lock_kp", "lock_kd")}


def _coerce(cls, d: dict):
  """Rebuilds a config dataclass from its JSON dict (lists back to tuples); unknown keys are an error."""
  fields = {f.name: f for f in dataclasses.fields(cls)}
  d = {k: v for k, v in d.items() if k not in _RETIRED.get(cls.__name__, ())}
  unknown = set(d) - set(fields)
  if unknown:
    raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)!r}")
  out = {}
  for k, v in d.items():
    if k == "fault_sampler" and isinstance(v, dict):
      v = _coerce(FaultConfig, v)
    elif k == "dr" and isinstance(v, dict):
      v = _coerce(DRConfig, v)
    elif k == "commands" and isinstance(v, dict):
      v = _coerce(CommandConfig, v)
    elif isinstance(v, list):
      v = tuple(v)
    out[k] = v
  return cls(**out)


def env_config_from_dict(d: dict) -> EnvConfig:
  return _coerce(EnvConfig, d)


def td3_config_from_dict(d: dict) -> TD3Config:
  return _coerce(TD3Config, d)


def train_config_from_dict(d: dict) -> TrainConfig:
  return _coerce(TrainConfig, d)
