"""mjx_quad: fault-tolerant quadruped gaits with TD3 on MJX."""
from mjx_quad.config import EnvConfig, FaultConfig, TD3Config, TrainConfig
from mjx_quad.env import AutoReset, QuadrupedEnv

__all__ = ["EnvConfig", "FaultConfig", "TD3Config", "TrainConfig", "QuadrupedEnv", "AutoReset"]
__version__ = "0.1.0"
