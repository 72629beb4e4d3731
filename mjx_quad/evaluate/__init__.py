"""evaluate: an exported policy measured, the public API in one namespace (`from mjx_quad import
evaluate as ev`), re-exported from one module per concept:

* `metrics`        pure numpy metrics on the trajectory dict (falls, COM path, COM deviation,
                   per-episode metrics, summaries); defines the trajectory dict.
* `rollout_mjx`    a policy loaded for JAX (`load`, `check_robot`, `jax_actor`) and the batched
                   MJX rollout (`rollout_mjx`), one jitted `lax.scan` per episode.
* `rollout_native` the native-MuJoCo backend (`NativeRobot`, `rollout_native`), written from
                   policy.json alone: the sim-to-sim check of the export.
* `scenarios`      faulty vs healthy scenarios (`SCENARIOS`, `run_scenario`), the single-fault
                   matrix (`matrix_specs`, `run_matrix`), text tables and `write_json`.
* `perturb`        perturbed physics for the native backend (`Perturbation`: a DRConfig, the rough
                   floor, the accurate solver), applied per robot as the DRConfig docstring says.
* `robustness`     the robustness suite (`eval.py --robustness`): named variants x fault cases.
* `pairs`          the double-fault matrix; `gait` the gait eval inside training; `plots` PNGs;
                   `video` the rollout replayed off-screen, failed joints in red.

Both backends roll the SAME scenario out and return the same trajectory dict. Imports `sim`,
`agent` and `deploy`; never `detect` or `train`.
"""
from mjx_quad.evaluate.metrics import (  # noqa: F401
    COM_SOURCE, METRIC_KEYS, com_deviation, episode_metrics, finish_trajectory, first_fall,
    quat_to_rpy_np, summarize, trajectory_metrics, valid_mask)
from mjx_quad.evaluate.rollout_mjx import (  # noqa: F401
    LoadedPolicy, actor_params, activations, check_robot, eval_env_config, get_env, jax_actor,
    load, rollout_mjx)
from mjx_quad.evaluate.rollout_native import (  # noqa: F401
    NATIVE_SOURCES, NativeRobot, fault_dicts, rollout_native)
from mjx_quad.evaluate.scenarios import (  # noqa: F401
    MIN_SPEED_MPS, SCENARIOS, SEED_TARGETS_MM, EvalError, check_onset, concat_faults, first_onset,
    matrix_onsets, matrix_table, matrix_specs, resolve_fault, rollout, run_matrix, run_scenario, scenario_table,
    stack_faults, start_keys, steps_for, write_json)
from mjx_quad.evaluate.perturb import Perturbation  # noqa: F401
from mjx_quad.deploy.export import PolicyError  # noqa: F401
