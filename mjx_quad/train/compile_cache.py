"""The persistent XLA compilation cache of the command-line tools (`train.py --compile-cache`).

A run compiles its training iteration and gait eval (tens of seconds: most of a GPU main job's
first minute); with the cache a later run of the same configuration loads them from disk instead.
JAX keys every entry by the computation, the jax/jaxlib versions, the backend and its flags, so
one directory serves several configurations, versions and devices without mixing them up.

Where: `--compile-cache DIR`; `none` turns it off; by default $JAX_COMPILATION_CACHE_DIR when set,
else $XDG_CACHE_HOME/mjx_quad/jax (~/.cache/mjx_quad/jax). A default directory that cannot be
written leaves the cache off with a one-line note; a named one is an error. The directory is not
capped (jax's size cap needs the `filelock` package, which we do not require): delete it to free the
space. Like any compiled code, the cache should live where only you can write.

MuJoCo Warp (`--impl warp`) compiles its CUDA kernels once per machine (76 s against the 18.5 s of
a warm start on an H100: benchmarks/RESULTS.md, run 9) into a cache of its own; `enable` puts it
in DIR/warp, beside jax's entries, so that one directory (and deleting it) covers both, unless
$WARP_CACHE_PATH names another. With `none` Warp keeps its own default (~/.cache/warp): Warp
cannot run without a kernel cache.
"""
from __future__ import annotations

import os
import tempfile
from typing import Optional

OFF = "none"
ENV_VAR = "JAX_COMPILATION_CACHE_DIR"
WARP_ENV_VAR = "WARP_CACHE_PATH"


def default_dir() -> str:
  base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
  return os.path.join(base, "mjx_quad", "jax")


def resolve(arg: Optional[str]) -> Optional[str]:
  """The directory `--compile-cache arg` names (None: off); arg None = the default."""
  if arg is None:
    return os.path.abspath(os.environ.get(ENV_VAR) or default_dir())
  if arg.strip().lower() == OFF:
    return None
  if not arg.strip():
    raise ValueError("--compile-cache '': give a directory or 'none'")
  return os.path.abspath(os.path.expanduser(arg))


def _check_writable(path: str) -> None:
  if os.path.exists(path) and not os.path.isdir(path):
    raise OSError(f"{path!r} exists and is not a directory")
  os.makedirs(path, exist_ok=True)
  fd, probe = tempfile.mkstemp(dir=path, prefix=".probe_")
  os.close(fd)
  os.remove(probe)


def enable(arg: Optional[str], say=print) -> Optional[str]:
  """Points jax at the cache `arg` names (call before the first compilation); returns the
  directory, or None when off. Raises ValueError for a named directory that cannot be written."""
  import jax
  path = resolve(arg)
  if path is not None:
    try:
      _check_writable(path)
    except OSError as e:
      if arg is not None:
        raise ValueError(f"--compile-cache {arg!r}: cannot write there ({e}); name another "
                         "directory or 'none'") from None
      say(f"note: compile cache off: the default {path!r} cannot be written ({e}); "
          "see --compile-cache")
      path = None
  if path is None:
    _update(jax, "jax_enable_compilation_cache", False)
    return None
  _update(jax, "jax_enable_compilation_cache", True)
  jax.config.update("jax_compilation_cache_dir", path)
  # read by warp.init, which runs after this (mjx_impl.check_impl at the env's construction)
  os.environ.setdefault(WARP_ENV_VAR, os.path.join(path, "warp"))
  return path


def _update(jax, name: str, value) -> None:
  try:  # an option a jax version lacks is left alone (the cache then follows its directory only)
    jax.config.update(name, value)
  except (AttributeError, KeyError, ValueError):
    pass


def warp_dir() -> Optional[str]:
  """Where MuJoCo Warp keeps its kernels when this process initialises it (None: Warp's default)."""
  return os.environ.get(WARP_ENV_VAR)


def current() -> Optional[str]:
  """The cache directory jax uses now (None: off), for a run's header."""
  import jax
  if not getattr(jax.config, "jax_enable_compilation_cache", True):
    return None
  return getattr(jax.config, "jax_compilation_cache_dir", None)
