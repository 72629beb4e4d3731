"""A training run's directory: its config.json, checkpoint restore, and policy exports.

RUN/config.json holds the configs (and a population's members); RUN/checkpoints/ the Orbax
checkpoints (`mjx_quad.train.checkpoint`); RUN/policy/ the exported policy (`mjx_quad.deploy.export`), and a
population's members their own under RUN/members/m<i>/policy. JSON writes are atomic.
"""
from __future__ import annotations

import json
import os
from typing import Any, Dict, Optional

import jax
import numpy as np

from mjx_quad.train import checkpoint, distributed, population
from mjx_quad.deploy import export
from mjx_quad.agent import hparams
from mjx_quad.agent import td3
from mjx_quad.config_json import env_config_from_dict, td3_config_from_dict, to_jsonable, train_config_from_dict

CKPT_SUBDIR = "checkpoints"
POLICY_SUBDIR = "policy"


def load_run_configs(run_dir: str):
  """(EnvConfig, TD3Config, TrainConfig) saved in RUN_DIR/config.json."""
  path = os.path.join(run_dir, "config.json")
  if not os.path.isfile(path):
    raise checkpoint.CheckpointError(f"{run_dir!r} is not a training run directory (no config.json)")
  try:
    with open(path) as f:
      d = json.load(f)
    return (env_config_from_dict(d["env"]), td3_config_from_dict(d["td3"]),
            train_config_from_dict(d["train"]))
  except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
    raise checkpoint.CheckpointError(f"corrupt config.json in {run_dir!r}: {e}") from None


def load_run_members(run_dir: str) -> Optional[list]:
  """The population saved in RUN_DIR/config.json (None for a single learner)."""
  with open(os.path.join(run_dir, "config.json")) as f:
    d = json.load(f)
  return population.members_from_json(d["members"]) if d.get("members") else None


def atomic_json(path: str, obj) -> None:
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump(to_jsonable(obj), f, indent=1)
  os.replace(tmp, path)


def restore(trainer, ts, ckpt_dir: str, configs: Dict[str, Any], say):
  tc = trainer.train_config
  expect = {"configs": {k: configs[k] for k in ("env", "td3")}}
  if tc.save_buffer:  # the buffer's leading axis is its shard (device) count
    expect["buffer_shards"] = trainer.num_shards

  def restore_tree():  # reads `expect` when called
    return checkpoint.restore(ckpt_dir, trainer.checkpoint_tree(ts), expect=expect,
                              normalize=_with_defaults, grown=("hp",))
  try:
    tree, meta, step = restore_tree()
  except checkpoint.CheckpointError as e:
    if "'buffer_shards'" not in str(e):
      raise
    if "(saved None, now 1)" not in str(e):
      raise checkpoint.CheckpointError(
          f"{e}: a saved replay buffer holds one ring per device of the run that saved it; "
          f"resume with --devices set to the saved count") from None
    del expect["buffer_shards"]  # saved before the count was recorded: single-device runs, one ring
    tree, meta, step = restore_tree()
  ts = trainer.from_checkpoint_tree(ts, tree)
  if getattr(trainer, "state_shardings", None) is not None:  # restored leaves -> mesh placement
    ts = distributed.put(ts, trainer.state_shardings)
  # fresh robots, noise and running returns for the resumed run, drawn from the restored RNG
  it = int(np.max(jax.device_get(ts.iteration)))
  if trainer.population:
    keys = jax.vmap(lambda k: jax.random.fold_in(k, it))(ts.rng)
    fresh = trainer.init(keys, ts.hp)
  else:
    fresh = trainer.init(jax.random.fold_in(ts.rng, it))
  ts = ts.replace(env_state=fresh.env_state, noise=fresh.noise, learner_return=fresh.learner_return)
  if trainer.mixing and meta.get("fault_mix"):  # the fault mix where the saved run left it
    ts = trainer.set_fault_mix(ts, np.asarray(meta["fault_mix"]["weights"], np.float32),
                               np.asarray(meta["fault_mix"]["onset_scale"], np.float32))
  say(f"  resumed from {ckpt_dir}/{step} (iteration {it}, "
      f"{it * trainer.train_config.num_envs * tc.env_steps_per_iter:,d} env steps)")
  return ts, meta


def _with_defaults(key: str, saved):
  """A saved 'configs' entry with the config fields added since it was written at their defaults."""
  if key != "configs" or not isinstance(saved, dict):
    return saved
  try:
    return {"env": to_jsonable(env_config_from_dict(saved["env"])),
            "td3": to_jsonable(td3_config_from_dict(saved["td3"]))}
  except (KeyError, TypeError, ValueError):
    return saved


def snapshot(trainer, ts, i: int) -> Dict[str, Any]:
  """Host copy of what learner i's policy export needs (actor, obs statistics, hyperparameters)."""
  m = trainer.member(ts, i)
  return jax.device_get({"actor_params": td3.policy_params(m.agent), "obs_stats": m.obs_stats, "hp": m.hp})


def export_learner(path: str, trainer, snap: Dict[str, Any], i: int, extra: Dict[str, Any]) -> None:
  """Writes learner i's policy (a `snapshot`) as a policy directory; its env_config and td3_config
  carry the learner's own hyperparameters (reward weights, kernel widths, learning rates, ...)."""
  # each float32 value as its shortest decimal (0.01, not 0.009999999776)
  values = {k: float(str(np.float32(v))) for k, v in hparams.as_dict(snap["hp"]).items()}
  env_cfg, td3_cfg = hparams.apply_to_configs(trainer.base_env.config, trainer.td3_config, values)
  export.save_policy(path, snap["actor_params"], env=trainer.base_env,
                     obs_stats=snap["obs_stats"] if trainer.train_config.normalize_obs else None,
                     train_config=trainer.train_config, td3_config=td3_cfg,
                     extra=dict(extra, env_config=to_jsonable(env_cfg), hparams=values, learner=i,
                                seed=trainer.members[i].seed))
