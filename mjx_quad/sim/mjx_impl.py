"""Which MJX implementation steps the physics (EnvConfig.impl): 'jax' (MJX-JAX) or 'warp' (MuJoCo
Warp inside MJX), and what each needs from the MuJoCo model: `check_impl` (a one-line error when
warp cannot be imported here) and `model_and_sizes` (the mjx.Model and the data sizes to put)."""
from __future__ import annotations

from typing import Dict, Tuple

from mjx_quad.sim import quiet_import as _quiet_import
from mjx_quad.sim.quiet_import import mjx as _quiet_mjx

mjx = _quiet_mjx()


def check_impl(impl: str) -> str:
  """The MJX implementation, or a one-line error when 'warp' cannot be imported here."""
  if impl == "warp":  # MJX 3.17 carries MuJoCo Warp itself (mujoco.mjx.third_party); it needs warp
    try:
      import warp
    except ImportError as e:
      raise ValueError(f"impl 'warp' needs the package warp-lang (pip install -e '.[warp]'): {e}") from None
    warp.config.log_level = max(warp.config.log_level, warp.LOG_WARNING)  # no banner, no kernel-load lines
    _quiet_import.warp_init(warp)
  return impl


def model_and_sizes(mj_model, impl: str, warp_worlds: int) -> Tuple[object, Dict[str, int]]:
  """(mjx.Model of `mj_model` for `impl`, the keyword sizes for mjx.put_data).

  Under 'warp': the solver's and its line search's iteration caps are our choice (world.py), not
  overflows to report (MJX-JAX stops there silently; a GPU kernel's printf also serialises its
  threads), so only buffer overflows (contacts, constraint rows) warn; contact buffers are shared
  by all robots of a vmapped batch (naconmax counts every world's): room for each robot's whole
  fixed contact set of MJX-JAX, for up to `warp_worlds` robots; constraint rows (njmax) are per
  robot."""
  model = mjx.put_model(mj_model, impl=impl)
  if impl != "warp":
    return model, {}
  from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType
  o = model.opt
  warn = int(o._impl.warn_overflow) & ~int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
  model = model.replace(opt=o.replace(_impl=o._impl.replace(warn_overflow=warn)))
  dj = mjx.make_data(mj_model)
  return model, dict(naconmax=int(dj._impl.contact.dist.shape[0]) * warp_worlds,
                     njmax=int(dj._impl.efc_J.shape[0]))
