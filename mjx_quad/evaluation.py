"""Evaluation of an exported policy: the public API in one namespace (`from mjx_quad import
evaluation as ev`), re-exported from one module per concept:

* `eval_metrics`   pure numpy metrics on the trajectory dict (falls, COM path, COM deviation,
                   per-episode metrics, summaries); defines the trajectory dict.
* `eval_mjx`       a policy loaded for JAX (`load`, `check_robot`, `jax_actor`) and the batched
                   MJX rollout (`rollout_mjx`), one jitted `lax.scan` per episode.
* `eval_native`    the native-MuJoCo backend (`NativeRobot`, `rollout_native`), written from
                   policy.json alone: the sim-to-sim check of the export.
* `eval_scenarios` faulty vs healthy scenarios (`SCENARIOS`, `run_scenario`), the single-fault
                   matrix (`matrix_specs`, `run_matrix`), text tables and `write_json`.

Both backends roll the SAME scenario out and return the same trajectory dict.
"""
from mjx_quad.eval_metrics import (  # noqa: F401
    COM_SOURCE, METRIC_KEYS, com_deviation, episode_metrics, finish_trajectory, first_fall,
    quat_to_rpy_np, summarize, trajectory_metrics, valid_mask)
from mjx_quad.eval_mjx import (  # noqa: F401
    LoadedPolicy, actor_params, activations, check_robot, eval_env_config, get_env, jax_actor,
    load, rollout_mjx)
from mjx_quad.eval_native import (  # noqa: F401
    NATIVE_SOURCES, NativeRobot, fault_dicts, rollout_native)
from mjx_quad.eval_scenarios import (  # noqa: F401
    MIN_SPEED_MPS, SCENARIOS, SEED_TARGETS_MM, EvalError, check_onset, concat_faults, first_onset,
    matrix_onsets, matrix_table, matrix_specs, resolve_fault, rollout, run_matrix, run_scenario, scenario_table,
    stack_faults, start_keys, steps_for, write_json)
from mjx_quad.export import PolicyError  # noqa: F401
