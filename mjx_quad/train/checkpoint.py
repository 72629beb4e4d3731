"""Orbax save/restore of the whole training state, plus a JSON manifest.

Layout: DIR/checkpoints/<step>/{state, meta}, written by orbax's
CheckpointManager, which writes into a temporary directory and renames it when
complete, so a crash mid-write never leaves a checkpoint that looks finished.
`meta` (JSON) holds the configs and counters; `restore` compares its configs
with the caller's before touching the arrays, so an incompatible checkpoint is
refused with a clear message, and a corrupt one raises CheckpointError naming
its path instead of being skipped.
"""
from __future__ import annotations

import dataclasses
import os
from typing import Any, Callable, Dict, Optional, Sequence, Set, Tuple

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from etils import epath


class CheckpointError(RuntimeError):
  """A checkpoint that is missing, corrupt or incompatible with this run."""


def _manager(directory: str, keep: int = 3, create: bool = True) -> ocp.CheckpointManager:
  options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=create,
                                         enable_async_checkpointing=False)
  return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def latest_step(directory: str) -> Optional[int]:
  if not os.path.isdir(directory):
    return None
  with _manager(directory, create=False) as m:
    return m.latest_step()


def save(directory: str, step: int, state: Any, meta: Dict[str, Any], keep: int = 3) -> str:
  """Saves `state` (a pytree of arrays) and `meta` (JSON-able) as checkpoint `step`."""
  with _manager(directory, keep) as m:
    m.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                         meta=ocp.args.JsonSave(meta)), force=True)
    m.wait_until_finished()
  return os.path.join(os.path.abspath(directory), str(step))


def restore(directory: str, target: Any, step: Optional[int] = None,
            expect: Optional[Dict[str, Any]] = None,
            normalize: Optional[Callable[[str, Any], Any]] = None,
            grown: Sequence[str] = ()) -> Tuple[Any, Dict[str, Any], int]:
  """Restores checkpoint `step` (default: latest) into the structure of `target`.

  expect: meta entries (e.g. configs) that must equal the saved ones; normalize(key, saved) maps
  a saved entry before the comparison (e.g. fills config fields added since with their defaults).
  grown: top-level entries of `target` that are dataclass records of arrays which may have gained
  fields since the checkpoint was written (e.g. the learners' hyperparameters): the fields the
  checkpoint lacks keep `target`'s values, the others are restored.
  """
  if not os.path.isdir(directory):
    raise CheckpointError(f"no checkpoint directory at {directory!r}")
  with _manager(directory, create=False) as m:
    step = m.latest_step() if step is None else step
    if step is None:
      raise CheckpointError(f"no checkpoint found in {directory!r}")
    path = os.path.join(os.path.abspath(directory), str(step))
    try:
      meta = m.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    except Exception as e:
      raise CheckpointError(f"corrupt checkpoint {path!r}: cannot read its metadata ({type(e).__name__}: {e})") from None
    for key, want in (expect or {}).items():
      got = meta.get(key)
      if normalize is not None and got is not None:
        got = normalize(key, got)
      if got != want:
        raise CheckpointError(
            f"checkpoint {path!r} is incompatible with this run: its {key!r} differs "
            f"(saved {meta.get(key)!r}, now {want!r})")
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
    try:
      saved = _saved_fields(path, target, grown)
      for key, have in saved.items():  # restore only the fields the checkpoint has
        abstract[key] = {f: getattr(abstract[key], f) for f in _field_names(target[key]) if f in have}
      state = m.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract)))["state"]
      for key in saved:  # the fields added since keep target's values
        state[key] = dataclasses.replace(target[key], **state[key])
    except Exception as e:
      raise CheckpointError(f"corrupt or incompatible checkpoint {path!r} ({type(e).__name__}: {str(e)[:300]})") from None
  # Re-materialise as plain (uncommitted) device arrays: orbax returns committed arrays, and a
  # jitted step fed those compiles a second time on its next call (measured: +34 s on CPU).
  state = jax.tree.map(lambda x: jnp.asarray(np.asarray(x)), state)
  return state, meta, step


def _field_names(record) -> Tuple[str, ...]:
  return tuple(f.name for f in dataclasses.fields(record))


def _saved_fields(path: str, target: Any, keys: Sequence[str]) -> Dict[str, Set[str]]:
  """{key: the fields the checkpoint at `path` holds under key}, for each key of `keys` where the
  checkpoint holds fewer fields than target[key] (written before fields were added)."""
  if not keys:
    return {}
  tree = ocp.StandardCheckpointHandler().metadata(epath.Path(path) / "state")
  return {k: set(tree[k]) for k in keys
          if k in tree and set(tree[k]) < set(_field_names(target[k]))}
