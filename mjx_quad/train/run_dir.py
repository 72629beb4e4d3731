"""A training run's directory: its config.json, checkpoint restore, and policy exports.

RUN/config.json holds the configs (and a population's members); RUN/checkpoints/ the Orbax
checkpoints (`mjx_quad.train.checkpoint`); RUN/policy/ the exported policy (`mjx_quad.deploy.export`), and a
population's members their own under RUN/members/m<i>/policy. JSON writes are atomic.
"""
from __future__ import annotations

import json
import os
import shutil
from typing import Any, Dict, Optional, Tuple

import jax
import numpy as np

from mjx_quad.train import checkpoint, distributed, population
from mjx_quad.deploy import export
from mjx_quad.agent import hparams
from mjx_quad.agent import td3
from mjx_quad.config_json import env_config_from_dict, td3_config_from_dict, to_jsonable, train_config_from_dict

CKPT_SUBDIR = "checkpoints"
POLICY_SUBDIR = "policy"
SKIPPED_SUBDIR = "skipped_checkpoints"  # checkpoints a resume passed over, set aside intact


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


def restore(trainer, ts, ckpt_dir: str, configs: Dict[str, Any], say, from_step: Optional[int] = None,
            warn=None):
  """`ts` from the newest checkpoint in `ckpt_dir` that restores completely (or checkpoint
  `from_step`), with fresh robots, noise and running returns; returns (ts, meta).

  Each newer checkpoint passed over gets one `warn` line saying why, and is set aside (moved,
  files untouched) to RUN/skipped_checkpoints/, so that the run goes on from the one restored
  and never overwrites or prunes it; unfinished writes (a crash mid-save) are removed. With
  none that restores, CheckpointError names each one's reason and nothing is moved."""
  warn = warn or say
  found = checkpoint.steps(ckpt_dir)
  if from_step is not None:
    if from_step not in found:
      raise checkpoint.CheckpointError(f"--from-checkpoint {from_step}: no checkpoint {from_step} in "
                                       f"{ckpt_dir!r} (there are: {', '.join(map(str, found)) or 'none'})")
    candidates = [from_step]
  else:
    candidates = found
  if not candidates:
    raise checkpoint.CheckpointError(f"no checkpoint found in {ckpt_dir!r}")
  reasons = []
  for step in candidates:
    try:
      tree, meta = _restore_step(trainer, ts, ckpt_dir, configs, step)
      break
    except checkpoint.CheckpointError as e:
      reasons.append((step, str(e)))
  else:
    if len(reasons) == 1:
      raise checkpoint.CheckpointError(reasons[0][1])
    raise checkpoint.CheckpointError(f"none of the {len(reasons)} checkpoints in {ckpt_dir!r} restores: "
                                     + "; ".join(f"{s}: {r}" for s, r in reasons))
  aside = os.path.join(os.path.dirname(os.path.abspath(ckpt_dir)), SKIPPED_SUBDIR)
  for s, why in reasons:
    warn(f"  skipped checkpoint {checkpoint.step_path(ckpt_dir, s)}: {why}; "
         f"kept as {checkpoint.set_aside(ckpt_dir, s, aside)}")
  for s in (x for x in found if x > step and x not in dict(reasons)):  # --from-checkpoint: newer ones
    warn(f"  checkpoint {checkpoint.step_path(ckpt_dir, s)} is newer than --from-checkpoint {step}; "
         f"kept as {checkpoint.set_aside(ckpt_dir, s, aside)}")
  checkpoint.remove_partial(ckpt_dir)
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
  ts = trainer.reset_guard(ts)  # the divergence guard's last finite state: the restored one
  if trainer.mixing and meta.get("fault_mix"):  # the fault mix where the saved run left it
    ts = trainer.set_fault_mix(ts, np.asarray(meta["fault_mix"]["weights"], np.float32),
                               np.asarray(meta["fault_mix"]["onset_scale"], np.float32))
  tc = trainer.train_config
  say(f"  resumed from {ckpt_dir}/{step} (iteration {it}, "
      f"{it * tc.num_envs * tc.env_steps_per_iter:,d} env steps)")
  meta["step"] = step
  return ts, meta


def _restore_step(trainer, ts, ckpt_dir: str, configs: Dict[str, Any], step: int):
  """(tree, meta) of checkpoint `step`, checked against the run's configs (CheckpointError)."""
  tc = trainer.train_config
  expect = {"configs": {k: configs[k] for k in ("env", "td3")}}
  if tc.save_buffer:  # the buffer's leading axis is its shard (device) count
    expect["buffer_shards"] = trainer.num_shards

  def restore_tree():  # reads `expect` when called
    return checkpoint.restore(ckpt_dir, trainer.checkpoint_tree(ts), step=step, expect=expect,
                              normalize=_with_defaults, grown=("hp",))[:2]
  try:
    return restore_tree()
  except checkpoint.CheckpointError as e:
    if "'buffer_shards'" not in str(e):
      raise
    if "(saved None, now 1)" not in str(e):
      raise checkpoint.CheckpointError(
          f"{e}: a saved replay buffer holds one ring per device of the run that saved it; "
          f"resume with --devices set to the saved count") from None
    del expect["buffer_shards"]  # saved before the count was recorded: single-device runs, one ring
    return restore_tree()


def save_checkpoint(ckpt_dir: str, step: int, tree, meta: Dict[str, Any], keep: int,
                    readable: Optional[int], verify: bool = True) -> Tuple[str, Optional[int]]:
  """Saves checkpoint `step` (`tree`: host arrays), checks that it reads back (`verify`: the
  same values, in host memory), then prunes all but the newest `keep`, never the newest checkpoint known to
  restore. Returns (its path, the newest readable step: `step`, or `readable` if it did not read
  back). A failed write raises CheckpointWriteError (one line naming the path); the checkpoints
  before it are untouched. A checkpoint `step` that exists (the one resumed from, when no
  iteration ran since) is kept as it is."""
  path = checkpoint.step_path(ckpt_dir, step)
  if os.path.isdir(path) and step == readable:
    return path, readable
  path = checkpoint.save(ckpt_dir, step, tree, meta)
  if verify:
    try:
      checkpoint.verify(ckpt_dir, step, tree)
    except checkpoint.CheckpointError as e:
      checkpoint.prune(ckpt_dir, keep, readable)
      raise checkpoint.CheckpointWriteError(f"{e}; it is not counted as readable") from None
  checkpoint.prune(ckpt_dir, keep, step)
  return path, step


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
  try:
    export.save_policy(path, snap["actor_params"], env=trainer.base_env,
                       obs_stats=snap["obs_stats"] if trainer.train_config.normalize_obs else None,
                       train_config=trainer.train_config, td3_config=td3_cfg,
                       extra=dict(extra, env_config=to_jsonable(env_cfg), hparams=values, learner=i,
                                  seed=trainer.members[i].seed))
  except (OSError, export.PolicyError) as e:
    recover_policy(path)  # a failure between export's two renames leaves the previous one as .old
    raise checkpoint.CheckpointWriteError(f"policy not written to {os.path.abspath(path)!r} "
                                          f"({type(e).__name__}: {e}); the previous one is kept") from None


def recover_policy(path: str) -> Optional[str]:
  """Puts back the previous policy directory where an export stopped between moving it to
  PATH.old and moving the new one in (a crash or a failed rename), and removes the temporary
  directories of exports cut off by a crash (call while holding the run's lock): returns what it
  put back, or None."""
  parent, name = os.path.split(os.path.abspath(path))
  for n in (os.listdir(parent) if os.path.isdir(parent) else ()):
    if n.startswith(f".tmp-{name}"):
      shutil.rmtree(os.path.join(parent, n), ignore_errors=True)
  old = path + ".old"
  if not os.path.exists(path) and os.path.isdir(old):
    os.rename(old, path)
    return f"restored the previous policy {path} from {old}"
  return None
