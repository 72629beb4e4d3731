"""sim: the simulated robot and its faults, as pure JAX/MJX functions of explicit state.

Owns the robot as data (`robot`, `robot_spec`, `robot_identity`), the world built from a spec
(`world`), the batched env (`env`, `auto_reset`), joint faults (`faults`) and reward terms
(`rewards`). Imports only `mjx_quad.config` / `config_json` / `xla_options` of ours.
"""
