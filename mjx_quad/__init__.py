"""mjx_quad: fault-tolerant quadruped gaits with TD3 on MJX.

Imports are lazy so that `mjx_quad.export.load_policy` (numpy only) works on a
robot computer without jax installed.
"""
from mjx_quad.config import EnvConfig, FaultConfig, TD3Config, TrainConfig

__all__ = ["EnvConfig", "FaultConfig", "TD3Config", "TrainConfig", "QuadrupedEnv", "AutoReset"]
__version__ = "0.1.0"


def __getattr__(name):
  if name in ("QuadrupedEnv", "AutoReset"):
    from mjx_quad import env
    return getattr(env, name)
  raise AttributeError(f"module 'mjx_quad' has no attribute {name!r}")
