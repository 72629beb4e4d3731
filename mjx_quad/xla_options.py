"""XLA compile options for the trainer's own functions (`TrainConfig.xla_options`, `--xla-options`).

`XLA_FLAGS` sets XLA's options for every function a process compiles; these go to the
`jax.jit(..., compiler_options=...)` of the `Trainer`'s init, iteration and gait eval alone. In the
peers benchmark ours and Brax's methods share one process, so an option that speeds ours' compile
(GPU run 17: `xla_gpu_autotune_level=0` cut the iteration's compile from 46.5 to 30.7 s, and ran it
3.2x slower) must not reach the yardstick's evaluator or the peers' own trainers.

Entries are XLA's option names without the leading `--`, as `name=value`:
  xla_gpu_enable_triton_gemm=false   xla_gpu_autotune_level=0
Values are typed as XLA wants them: true / false -> bool, an integer -> int, another number ->
float, else the string; a quoted value ('5', "true") is the string inside the quotes. XLA checks names and values when it compiles; `check` compiles a tiny
function with them first, so a misspelt name or a bad value is a one-line ValueError at the start
of a run, not an error in the middle of its first compile. JAX accepts compiler options only on a
top-level jit: a function jitted with them cannot be traced inside another jit.
"""
from __future__ import annotations

import re
from typing import Any, Dict, Optional, Sequence

_NAME = re.compile(r"xla_[a-z0-9_]+")


def _value(s: str) -> Any:
  if len(s) >= 2 and s[0] == s[-1] and s[0] in "'\"":  # quoted: the string itself
    return s[1:-1]
  low = s.strip().lower()
  if low in ("true", "false"):
    return low == "true"
  for kind in (int, float):
    try:
      return kind(s)
    except ValueError:
      pass
  return s


def parse(entries: Sequence[str]) -> Dict[str, Any]:
  """('name=value', ...) -> {name: typed value}; a malformed entry, a name that is not an XLA
  option's (xla_...) or a name given twice is a one-line ValueError naming it."""
  if isinstance(entries, str):
    raise ValueError(f"xla_options must be a sequence of 'name=value' strings, got the string {entries!r}")
  out: Dict[str, Any] = {}
  for e in entries:
    name, eq, value = str(e).partition("=")
    name = name.strip().lstrip("-")
    if not eq or not value.strip():
      raise ValueError(f"XLA option {e!r}: expected name=value, e.g. xla_gpu_autotune_level=0")
    if not _NAME.fullmatch(name):
      raise ValueError(f"XLA option {e!r}: {name!r} is not an XLA option name (xla_...)")
    if name in out:
      raise ValueError(f"XLA option {name!r} given twice")
    out[name] = _value(value.strip())
  return out


def check(options: Dict[str, Any]) -> None:
  """Compile a tiny function with `options` on the default backend: XLA's refusal of a name or a
  value becomes a one-line ValueError naming the options."""
  if not options:
    return
  import jax
  import jax.numpy as jnp
  try:
    jax.jit(lambda x: x + 1, compiler_options=options).lower(jnp.zeros(())).compile()
  except Exception as e:  # XLA's INVALID_ARGUMENT (JaxRuntimeError), first line only
    first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    raise ValueError(f"XLA options {options}: {first}") from None


def jit_options(entries: Sequence[str]) -> Optional[Dict[str, Any]]:
  """`parse` then `check`: the compiler_options for jax.jit, or None where there are none."""
  options = parse(entries)
  check(options)
  return options or None
