"""mjx_quad: fault-tolerant quadruped gaits with TD3 on MJX.

Imports are lazy so that `mjx_quad.deploy.export.load_policy` (numpy only) works on a
robot computer without jax installed.
"""
from mjx_quad.config import EnvConfig, FaultConfig, TD3Config, TrainConfig

__all__ = ["EnvConfig", "FaultConfig", "TD3Config", "TrainConfig", "QuadrupedEnv", "AutoReset"]
__version__ = "0.1.0"


def __getattr__(name):
  if name == "QuadrupedEnv":
    from mjx_quad.sim.env import QuadrupedEnv
    return QuadrupedEnv
  if name == "AutoReset":
    from mjx_quad.sim.auto_reset import AutoReset
    return AutoReset
  raise AttributeError(f"module 'mjx_quad' has no attribute {name!r}")
