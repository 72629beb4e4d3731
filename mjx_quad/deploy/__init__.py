"""deploy: what runs on the robot computer: the policy format and numpy-only inference.

Owns `export` (policy.json + actor.npz written atomically, `load_policy` in numpy, ONNX).
Importing it needs numpy only: no jax, no mujoco. Writing a policy reads the robot's identity
from `mjx_quad.sim` lazily; nothing here imports `agent`, `train`, `evaluate` or `detect`.
"""
