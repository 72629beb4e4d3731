"""deploy: what runs on the robot computer: the policy format and the numpy-only runtime.

Owns `export` (policy.json + actor.npz written atomically, `load_policy` in numpy, ONNX) and
`controller` (`Controller`: raw onboard sensor readings -> joint targets and PD gains at the
control rate, with its own history, normalisation and clipping; docs/deploy.md).
Importing either needs numpy only: no jax, no mujoco. Writing a policy reads the robot's identity
and observation layout from `mjx_quad.sim` lazily; nothing here imports `agent`, `train`,
`evaluate` or `detect`.
"""
