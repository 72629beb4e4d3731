"""Orbax save/restore of the whole training state, plus a JSON manifest.

Layout: DIR/<step>/{state, meta}, written by orbax's CheckpointManager, which writes into a
temporary directory (<step>.orbax-checkpoint-tmp-*) and renames it when complete, so a crash
mid-write never leaves a checkpoint that looks finished. `meta` (JSON) holds the configs and
counters; `restore` compares its configs with the caller's before touching the arrays, so an
incompatible checkpoint is refused with a clear message, and a corrupt one raises
CheckpointError naming its path.

Nothing here deletes a checkpoint but `prune`, which keeps the newest `keep` and, always, the
one named `protect` (the newest that is known to restore); `save` never overwrites an existing
step. A failed write (disk full, permission, a vanished directory) raises CheckpointWriteError,
one line naming the path, and leaves no partial directory behind: the previous checkpoints are
untouched. `set_aside` moves a checkpoint out of the run's list without touching its files.
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Set, Tuple

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from etils import epath

TMP_MARK = ".orbax-checkpoint-tmp"


class CheckpointError(RuntimeError):
  """A checkpoint that is missing, corrupt or incompatible with this run."""


class CheckpointWriteError(CheckpointError):
  """A checkpoint (or policy export) that could not be written."""


def _manager(directory: str, create: bool = True) -> ocp.CheckpointManager:
  # max_to_keep None: orbax prunes nothing (`prune` does, never the last readable checkpoint)
  options = ocp.CheckpointManagerOptions(max_to_keep=None, create=create,
                                         enable_async_checkpointing=False)
  return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def steps(directory: str) -> List[int]:
  """The finished checkpoints' steps in `directory`, newest first (temporary dirs left out)."""
  if not os.path.isdir(directory):
    return []
  return sorted((int(n) for n in os.listdir(directory)
                 if n.isdigit() and os.path.isdir(os.path.join(directory, n))), reverse=True)


def latest_step(directory: str) -> Optional[int]:
  s = steps(directory)
  return s[0] if s else None


def step_path(directory: str, step: int) -> str:
  return os.path.join(os.path.abspath(directory), str(step))


def remove_partial(directory: str) -> List[str]:
  """Removes the temporary directories of unfinished writes (a crash mid-save); call only while
  holding the run's lock (no other writer). Returns what it removed."""
  gone = []
  if os.path.isdir(directory):
    for n in os.listdir(directory):
      if TMP_MARK in n:
        shutil.rmtree(os.path.join(directory, n), ignore_errors=True)
        gone.append(n)
  return gone


def save(directory: str, step: int, state: Any, meta: Dict[str, Any]) -> str:
  """Saves `state` (a pytree of arrays) and `meta` (JSON-able) as checkpoint `step`; returns its
  path. An existing checkpoint `step` is kept, not overwritten (CheckpointError)."""
  path = step_path(directory, step)
  if os.path.exists(path):
    raise CheckpointError(f"checkpoint {path!r} already exists: kept, not overwritten")
  try:
    with _manager(directory) as m:
      m.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                           meta=ocp.args.JsonSave(meta)))
      m.wait_until_finished()
  except Exception as e:
    _remove_partial(directory, step, path)
    raise CheckpointWriteError(f"checkpoint not written to {path!r} ({type(e).__name__}: "
                               f"{str(e).splitlines()[0][:200] if str(e) else ''})") from None
  return path


def _remove_partial(directory: str, step: int, path: str, settle_s: float = 2.0) -> None:
  """Removes what a failed save of `step` left (orbax's temporary directory, an incomplete
  checkpoint). Orbax's array writes run in threads of their own that can still create files after
  the save has failed, so this repeats until nothing partial has reappeared for 0.2 s (at most
  `settle_s`); seen under load in tests/test_resume.py."""
  def partial():
    names = os.listdir(directory) if os.path.isdir(directory) else ()
    out = [os.path.join(directory, n) for n in names if n.startswith(f"{step}{TMP_MARK}")]
    return out + ([path] if os.path.isdir(path) and not _complete(path) else [])
  quiet, deadline = 0, time.monotonic() + settle_s
  while quiet < 4 and time.monotonic() < deadline:
    left = partial()
    for p in left:
      shutil.rmtree(p, ignore_errors=True)
    quiet = 0 if left else quiet + 1
    time.sleep(0.05)


def verify(directory: str, step: int, tree: Any) -> None:
  """Reads checkpoint `step` back into host memory and checks it holds `tree` (numpy leaves, as
  saved) exactly; CheckpointError if it does not."""
  path = step_path(directory, step)
  try:
    with _manager(directory, create=False) as m:
      got = m.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore(),
                                                   state=ocp.args.StandardRestore(tree)))["state"]
    same = jax.tree.structure(got) == jax.tree.structure(tree) and all(
        np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(tree)))
  except Exception as e:
    raise CheckpointError(f"checkpoint {path!r} does not read back ({type(e).__name__}: "
                          f"{' '.join(str(e).split())[:200]})") from None
  if not same:
    raise CheckpointError(f"checkpoint {path!r} reads back other values than were saved")


def _complete(path: str) -> bool:
  return all(os.path.isdir(os.path.join(path, p)) for p in ("state", "meta"))


def prune(directory: str, keep: int, protect: Optional[int]) -> List[int]:
  """Deletes all but the newest `keep` checkpoints, never `protect`; returns the deleted steps."""
  gone = []
  for s in steps(directory)[keep:]:
    if s != protect:
      shutil.rmtree(step_path(directory, s), ignore_errors=True)
      gone.append(s)
  return gone


def set_aside(directory: str, step: int, aside_dir: str) -> str:
  """Moves checkpoint `step` into `aside_dir` (as <step>, or <step>.<n> if taken), files
  untouched; returns where it went."""
  os.makedirs(aside_dir, exist_ok=True)
  dest, n = os.path.join(aside_dir, str(step)), 1
  while os.path.exists(dest):
    dest, n = os.path.join(aside_dir, f"{step}.{n}"), n + 1
  os.rename(step_path(directory, step), dest)
  return dest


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
  step = latest_step(directory) if step is None else step
  if step is None:
    raise CheckpointError(f"no checkpoint found in {directory!r}")
  path = step_path(directory, step)
  if not os.path.isdir(path):
    raise CheckpointError(f"no checkpoint {path!r} (there are: {steps(directory) or 'none'})")
  with _manager(directory, create=False) as m:
    try:
      meta = m.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
      if not isinstance(meta, dict):
        raise ValueError(f"metadata is {type(meta).__name__}, not a JSON object")
    except Exception as e:
      raise CheckpointError(f"corrupt checkpoint {path!r}: cannot read its metadata ({type(e).__name__}: "
                            f"{str(e).splitlines()[0][:200] if str(e) else ''})") from None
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
      raise CheckpointError(f"corrupt or incompatible checkpoint {path!r} ({type(e).__name__}: "
                            f"{' '.join(str(e).split())[:300]})") from None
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
