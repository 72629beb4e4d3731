#!/usr/bin/env python
"""Mutation check: every listed one-line bug must make the tests that cover it FAIL.

For each mutation (file, exact old text, new text, covering pytest selection) this copies the
repository to a temporary directory, applies the mutation there (an error if the old text does
not occur exactly once), runs only the covering tests with pytest, and counts the mutation as
caught when pytest reports failing tests (exit status 1). It exits non-zero if any mutation
survives or errs (no tests collected, collection error, a string that no longer matches).

    python tests/mutations.py              # all (~15 min on 2 CPU cores: each run compiles MJX)
    python tests/mutations.py --list       # names and covering tests
    python tests/mutations.py --check      # only check that every old text matches exactly once
    python tests/mutations.py NAME ...     # the named mutations only
    MJX_QUAD_MUTATIONS=1 python -m pytest -q tests/test_mutations.py   # the same, as a slow test

No dependency beyond pytest and pytest-xdist (both in the test extras; each run is in-process,
`-n 0`). The working tree is copied as it is (uncommitted changes included), without .git, .venv
and run outputs.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import time
from typing import List, Tuple

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
IGNORE = shutil.ignore_patterns(".git", ".venv", "venv", "runs", "out", "__pycache__", ".pytest_cache",
                                "*.egg-info", ".tmp-*")


@dataclasses.dataclass(frozen=True)
class Mutation:
  name: str
  file: str
  old: str
  new: str
  tests: Tuple[str, ...]  # pytest arguments: node ids, files, "-k", "expr"


EL = "tests/test_env_links.py"
LK = "tests/test_links.py"
ON = "tests/test_onnx.py"
RB = "tests/test_robustness.py"

MUTATIONS: List[Mutation] = [
    # ----------------------------------------------------------- auto_reset.py: auto-reset
    Mutation("autoreset_resets_with_old_fault", "mjx_quad/sim/auto_reset.py",
             'fresh = self.reset(k_reset, state.info["fault"] if self.keep_fault else None,',
             'fresh = self.reset(k_reset, state.info["fault"],',
             (f"{EL}::test_auto_reset_redraws_the_fault_unless_kept",)),
    Mutation("autoreset_ignores_keep_fault", "mjx_quad/sim/auto_reset.py",
             'fresh = self.reset(k_reset, state.info["fault"] if self.keep_fault else None,',
             "fresh = self.reset(k_reset, None,",
             (f"{EL}::test_auto_reset_redraws_the_fault_unless_kept",)),
    Mutation("autoreset_mix_weights_not_passed_on", "mjx_quad/sim/auto_reset.py",
             'mix.get("fault_weights"), mix.get("onset_scale"))', "None, None)",
             (f"{EL}::test_auto_reset_mix_draws_fresh_faults_with_the_robots_weights",)),
    Mutation("sampler_weighted_first_joint_not_first", "mjx_quad/sim/faults.py",
             "rank = jnp.where(jnp.arange(_N) == first, -1, rank)", "rank = rank",
             ("tests/test_fault_mix.py::test_weighted_sampler_follows_the_weights",)),
    Mutation("balance_ignores_failures", "mjx_quad/train/fault_mix.py",
             "fail = (1.0 - np.clip(np.asarray(success, np.float64)[1:], 0.0, 1.0) + FLOOR) * pf",
             "fail = pf",
             ("tests/test_fault_mix.py::test_balance_weights_by_hand",)),
    Mutation("autoreset_fault_left_out_of_reset_selection", "mjx_quad/sim/auto_reset.py",
             'keep = {k: info[k] for k in ("rng", "truncation")}',
             'keep = {k: info[k] for k in ("rng", "truncation", "fault")}',
             (f"{EL}::test_auto_reset_redraws_the_fault_unless_kept",)),
    # ---------------------------------------------------------------- env.py: episode end
    Mutation("last_step_fall_flagged_truncated", "mjx_quad/sim/env.py",
             "truncated = (steps >= cfg.episode_steps) & ~terminated",
             "truncated = (steps >= cfg.episode_steps)",
             (f"{EL}::test_a_fall_on_the_last_step_terminates",)),
    Mutation("min_height_threshold_off", "mjx_quad/sim/env.py",
             "fell = ((data.qpos[2] < cfg.min_height)",
             "fell = ((data.qpos[2] < 0.96 * cfg.min_height)",
             (EL, "-k", "fall_thresholds")),
    Mutation("max_tilt_threshold_off", "mjx_quad/sim/env.py",
             "self._max_tilt = float(np.deg2rad(config.max_tilt_deg))",
             "self._max_tilt = float(np.deg2rad(config.max_tilt_deg + 2.0))",
             (EL, "-k", "fall_thresholds")),
    Mutation("pitch_test_reads_yaw", "mjx_quad/sim/env.py",
             "| (jnp.abs(rpy[1]) > self._max_tilt))",
             "| (jnp.abs(rpy[2]) > self._max_tilt))",
             (EL, "-k", "fall_thresholds")),
    Mutation("min_height_default", "mjx_quad/config.py",
             "min_height: float = 0.15", "min_height: float = 0.155",
             (EL, "-k", "fall_thresholds")),
    Mutation("max_tilt_default", "mjx_quad/config.py",
             "max_tilt_deg: float = 60.0", "max_tilt_deg: float = 62.0",
             (EL, "-k", "fall_thresholds")),
    Mutation("observe_fault_ignored_in_obs", "mjx_quad/sim/env.py",
             "    if self.config.observe_fault:\n      parts += flags",
             "    if True:\n      parts += flags",
             (f"{EL}::test_observation_without_fault_flags",)),
    Mutation("final_obs_is_the_reset_obs", "mjx_quad/sim/auto_reset.py",
             "info.update(final_obs=nxt.obs,", "info.update(final_obs=jnp.where(done, fresh.obs, nxt.obs),",
             (f"{LK}::test_next_obs_is_the_next_obs_unless_the_episode_ended",)),
    # ---------------------------------------------------------------- env.py: fault timing
    Mutation("torque_mask_once_per_control_step", "mjx_quad/sim/env.py",
             "return faults.mask_torque(tau, fault, data.time + self._fault_t_tol)",
             "return faults.mask_torque(tau, fault, jnp.floor(data.time / cfg.control_dt + 1e-3) * cfg.control_dt"
             " + self._fault_t_tol)",
             (EL, "-k", "first_substep and free")),
    Mutation("lock_once_per_control_step", "mjx_quad/sim/env.py",
             "_, locked_now = faults.active(fault, data.time + self._fault_t_tol)",
             "_, locked_now = faults.active(fault, jnp.floor(data.time / self.config.control_dt + 1e-3)"
             " * self.config.control_dt + self._fault_t_tol)",
             (EL, "-k", "first_substep and locked")),
    Mutation("lock_angle_recaptured_every_substep", "mjx_quad/sim/env.py",
             "newly = locked_now & ~data.eq_active[self._eq]", "newly = locked_now",
             ("tests/test_faults.py::test_locked_joint_holds_onset_angle_under_random_actions",)),
    Mutation("fault_clock_tolerance_too_wide_for_9s_drift", "mjx_quad/sim/env.py",
             "self._fault_t_tol = 0.1 * self.robot.physics_dt",
             "self._fault_t_tol = 0.49 * self.robot.physics_dt",
             (EL, "-k", "first_substep and onset_9s")),
    Mutation("fault_clock_without_tolerance", "mjx_quad/sim/env.py",
             "self._fault_t_tol = 0.1 * self.robot.physics_dt",
             "self._fault_t_tol = 0.0 * self.robot.physics_dt",
             (EL, "-k", "first_substep and free")),
    # ---------------------------------------------------------------- env.py: rewards, NaN
    Mutation("fall_penalty_dropped", "mjx_quad/sim/env.py",
             "reward = jnp.where(finite, reward + cfg.fall_penalty * fell, 0.0)",
             "reward = jnp.where(finite, reward, 0.0)",
             (f"{LK}::test_rewards_are_the_seed_reward_plus_fall_penalty",)),
    Mutation("nonfinite_obs_not_zeroed", "mjx_quad/sim/env.py",
             "obs = jnp.where(finite, self._obs(data, m, action, fault, history, dr, odo, cmd), 0.0)",
             "obs = self._obs(data, m, action, fault, history, dr, odo, cmd)",
             (f"{LK}::test_buffer_rows_terminated_truncated_by_hand",)),
    # ---------------------------------------------------------------- export.py: ONNX / numpy policy
    Mutation("onnx_clip_node_deleted", "mjx_quad/deploy/export.py",
             'helper.make_node("Clip", ["scaled", "clip_lo", "clip_hi"], ["normed"])',
             'helper.make_node("Identity", ["scaled"], ["normed"])',
             (f"{ON}::test_fresh_export_with_a_zero_variance_input",)),
    Mutation("numpy_policy_clip_deleted", "mjx_quad/deploy/export.py",
             "x = np.clip((x - self._mean) / self._std, -self._clip, self._clip)",
             "x = (x - self._mean) / self._std",
             (ON,)),
    Mutation("exported_std_without_epsilon", "mjx_quad/deploy/export.py",
             "np.sqrt(var + 1e-8)", "np.sqrt(var)",
             (f"{ON}::test_fresh_export_with_a_zero_variance_input",)),
    # ---------------------------------------------------------------- training.py (being rewritten:
    # update these strings to the new code where they stop matching)
    Mutation("transition_terminated_always_zero", "mjx_quad/train/iteration.py",
             "terminated=nxt.done * (1.0 - trunc)", "terminated=0.0 * nxt.done",
             (f"{LK}::test_buffer_rows_terminated_truncated_by_hand",)),
    Mutation("transition_truncated_always_zero", "mjx_quad/train/iteration.py",
             "truncated=trunc)", "truncated=0.0 * trunc)",
             (f"{LK}::test_buffer_rows_terminated_truncated_by_hand",)),
    Mutation("checkpoint_drops_saved_buffer", "mjx_quad/train/state.py",
             "if save_buffer:", "if False:",
             (f"{LK}::test_resume_restores_every_leaf_exactly",)),
    Mutation("next_obs_is_reset_obs", "mjx_quad/train/iteration.py",
             'next_obs=nxt.info["final_obs"]', "next_obs=nxt.obs",
             (f"{LK}::test_next_obs_is_the_next_obs_unless_the_episode_ended",)),
    Mutation("warmup_one_iteration_too_long", "mjx_quad/train/iteration.py",
             "warm = env_steps_so_far < tc.warmup_steps", "warm = env_steps_so_far <= tc.warmup_steps",
             (f"{LK}::test_warmup_then_the_deterministic_policy",)),
    Mutation("nonfinite_not_counted", "mjx_quad/train/iteration.py",
             'nonfinite=ts.nonfinite + jnp.sum(nxt.metrics["nonfinite"]).astype(jnp.int32)',
             "nonfinite=ts.nonfinite",
             (f"{LK}::test_buffer_rows_terminated_truncated_by_hand",)),
    Mutation("resume_of_an_older_checkpoint_wants_every_new_field", "mjx_quad/train/checkpoint.py",
             "for f in _field_names(target[key]) if f in have}", "for f in _field_names(target[key])}",
             (f"{LK}::test_resume_of_a_checkpoint_from_before_a_hyperparameter_was_added",)),
    Mutation("resume_forgets_obs_stats", "mjx_quad/train/state.py",
             'obs_stats=tree["obs_stats"], rng=tree["rng"],', 'rng=tree["rng"],',
             (f"{LK}::test_resume_restores_every_leaf_exactly",)),
    Mutation("resume_forgets_rng", "mjx_quad/train/state.py",
             'obs_stats=tree["obs_stats"], rng=tree["rng"],', 'obs_stats=tree["obs_stats"],',
             (f"{LK}::test_resume_restores_every_leaf_exactly",)),
    Mutation("resume_forgets_target_networks", "mjx_quad/train/state.py",
             'ts = ts.replace(agent=tree["agent"],',
             'ts = ts.replace(agent=tree["agent"].replace(target_actor_params=ts.agent.target_actor_params, '
             'target_critic_params=ts.agent.target_critic_params),',
             (f"{LK}::test_resume_restores_every_leaf_exactly",)),
    Mutation("resume_forgets_optimiser_state", "mjx_quad/train/state.py",
             'ts = ts.replace(agent=tree["agent"],',
             'ts = ts.replace(agent=tree["agent"].replace(critic_opt_state=ts.agent.critic_opt_state),',
             (f"{LK}::test_resume_restores_every_leaf_exactly",)),
    Mutation("resume_forgets_buffer", "mjx_quad/train/state.py",
             '    ts = ts.replace(buffer=tree["buffer"])', "    pass",
             (f"{LK}::test_resume_restores_every_leaf_exactly",)),
    # ---------------------------------------------------------------- runner.py (being rewritten)
    Mutation("sigterm_not_handled", "mjx_quad/train/runner.py",
             "for s in (signal.SIGINT, signal.SIGTERM)}", "for s in (signal.SIGINT,)}",
             (LK, "-k", "signal"),),
    Mutation("stop_rule_ignores_the_100_episode_window", "mjx_quad/train/runner.py",
             "np.all(count >= training.RECENT) and ", "",
             (f"{LK}::test_stop_rule_waits_for_100_finished_episodes",)),
    Mutation("no_save_on_stop", "mjx_quad/train/runner.py",
             "path = save(stop_reason, final=True)", "path = None",
             (LK, "-k", "signal or budget")),
    # ---------------------------------------------------------------- learning loop (issue 9/10)
    Mutation("gait_stop_on_mean_not_worst_case", "mjx_quad/train/stopping.py",
             'ok = s["min_success"] >= self.threshold', 'ok = s["mean_success"] >= self.threshold',
             ("tests/test_gait_stop.py",)),
    Mutation("gait_eval_ignores_falls", "mjx_quad/evaluate/gait.py",
             "success = up & (jnp.abs(", "success = (jnp.abs(",
             ("tests/test_gait_stop.py",)),
    Mutation("learner_reward_weights_ignored", "mjx_quad/agent/hparams.py",
             "reward = reward + (getattr(hp, name) - config_hp[name]) * metrics[term]",
             "reward = reward + 0.0 * metrics[term]",
             ("tests/test_population.py",)),
    Mutation("learner_kernel_ignored", "mjx_quad/agent/hparams.py",
             "reward = reward + jnp.where(same | broken, 0.0, delta)", "reward = reward",
             ("tests/test_population.py::test_learner_reward_pays_the_learners_own_terms",)),
    Mutation("learner_kernel_from_config", "mjx_quad/agent/hparams.py",
             'metrics["r_yo"], hp.track_sigma, hp.lateral_sigma)',
             'metrics["r_yo"], config_hp["track_sigma"], hp.lateral_sigma)',
             ("tests/test_population.py::test_learner_reward_pays_the_learners_own_terms",)),
    Mutation("learner_return_from_env", "mjx_quad/train/iteration.py",
             "ep_return = ts.learner_return + reward", "ep_return = ts.learner_return + nxt.reward",
             ("tests/test_population.py::test_population_members_equal_single_runs",)),
    Mutation("eval_not_compiled_ahead", "mjx_quad/train/runner.py",
             "ahead = not multi_process and not budget and", "ahead = False and",
             ("tests/test_links.py::test_time_bounded_run_compiles_the_gait_eval_ahead",)),
    Mutation("sway_term_reads_forward_speed", "mjx_quad/sim/rewards.py",
             "vx, vy = qvel[0], qvel[1]", "vx, vy = qvel[0], qvel[0]",
             ("tests/test_path_obs.py",)),
    Mutation("heading_not_zeroed_at_the_first_reading", "mjx_quad/deploy/controller.py",
             "yaw0 = psi if yaw0 is None else yaw0", "yaw0 = 0.0",
             ("tests/test_deploy.py::test_a_heading_policy_zeroes_the_yaw_at_its_first_reading",)),
    Mutation("odometry_integrates_the_first_reading", "mjx_quad/deploy/controller.py",
             "      if self.steps:\n        v = np.asarray(body_vel", "      if True:\n        v = np.asarray(body_vel",
             ("tests/test_odometry.py::test_controller_odometry_equals_the_env_and_zeroes_at_its_start_yaw",)),
    Mutation("odometry_ignores_the_start_yaw", "mjx_quad/deploy/controller.py",
             "np.array([c * vw[0] + sn * vw[1], c * vw[1] - sn * vw[0]])", "vw[:2]",
             ("tests/test_odometry.py::test_controller_odometry_equals_the_env_and_zeroes_at_its_start_yaw",)),
    Mutation("native_odometry_integrates_the_first_step", "mjx_quad/evaluate/rollout_native.py",
             "if nr.observes_odometry and k > 0:", "if nr.observes_odometry:",
             ("tests/test_odometry.py::test_native_odometry_sums_its_own_velocity_estimate",)),
    Mutation("native_odometry_integrates_the_true_velocity", "mjx_quad/evaluate/rollout_native.py",
             'ms[b]["lin_vel"], nr.control_dt) for b in range(B)])',
             'observation.rotate_to_body(datas[b].qpos[3:7], datas[b].qvel[0:3]), nr.control_dt) for b in range(B)])',
             ("tests/test_odometry.py::test_native_odometry_sums_its_own_velocity_estimate",)),
    Mutation("pay_on_path_pays_everywhere", "mjx_quad/sim/rewards.py",
             'km = km * terms["r_track"]', "km = km", ("tests/test_odometry.py::test_pay_on_path_by_hand",)),
    Mutation("k2_acts_on_the_kernel_offset", "mjx_quad/sim/rewards.py",
             "return shared if shared is not None else (term if term in names else None)",
             "return term if term in names else shared", ("tests/test_odometry.py::test_pay_on_path_by_hand",)),
    Mutation("env_odometry_skips_the_rotation", "mjx_quad/sim/observation.py",
             "return odo + dt * rotate_to_world(quat, lin_vel_body, xp)[..., :2]", "return odo + dt * lin_vel_body[..., :2]",
             ("tests/test_odometry.py::test_rotate_to_world_matches_mujoco_and_a_yawed_torso_by_hand",)),
    Mutation("command_never_redrawn", "mjx_quad/sim/commands.py",
             "return (jnp.where(due, sample(cfg, k_cmd), cmd),", "return (cmd,",
             ("tests/test_commands.py::test_draws_follow_the_ranges_and_the_zero_share",
              "tests/test_commands.py::test_env_observes_its_command_and_is_paid_for_the_one_it_acted_on")),
    Mutation("command_zero_share_inverted", "mjx_quad/sim/commands.py",
             "jax.random.uniform(k_zero) < cfg.zero_share", "jax.random.uniform(k_zero) > cfg.zero_share",
             ("tests/test_commands.py::test_draws_follow_the_ranges_and_the_zero_share",)),
    Mutation("command_reward_ignores_vy", "mjx_quad/sim/rewards.py",
             "jnp.square(x.v_side - cmd[1])", "jnp.square(x.v_side)", ("tests/test_commands.py::test_command_reward_by_hand",)),
    Mutation("schedule_segment_starts_late", "mjx_quad/sim/commands.py",
             "xp.sum(sched[:, 0] <= t + 1e-3)", "xp.sum(sched[:, 0] <= t)",
             ("tests/test_commands.py::test_a_schedule_holds_each_segment_until_the_next",)),
    Mutation("command_yaw_width_is_the_lin_width", "mjx_quad/sim/rewards.py",
             "/ cc.yaw_sigma)", "/ cc.lin_sigma)", ("tests/test_commands.py::test_command_reward_by_hand",)),
    Mutation("commanded_path_does_not_turn", "mjx_quad/evaluate/command_eval.py",
             "psi = yaw0 + w * tau", "psi = yaw0 + 0.0 * tau",
             ("tests/test_commands.py::test_path_deviation_by_hand",)),
    Mutation("suites_ignore_the_schedule", "eval.py",
             "lp = command_eval.with_schedule(lp, schedule)", "pass",
             ("tests/test_commands.py::test_eval_cli_plays_a_schedule_natively",)),
    Mutation("gyro_bias_heading_does_not_drift", "mjx_quad/evaluate/native_robot.py",
             "heading(self.imu_quat(d, gyro_bias), np)", "heading(d.qpos[3:7], np)",
             ("tests/test_odometry.py::test_native_gyro_bias_turns_the_heading_and_the_odometry_by_bias_times_t",)),
    Mutation("gyro_bias_odometry_not_turned", "mjx_quad/evaluate/rollout_native.py",
             "odometry_step(odo[b], nr.imu_quat(datas[b], bias[b])", "odometry_step(odo[b], datas[b].qpos[3:7]",
             ("tests/test_odometry.py::test_native_gyro_bias_turns_the_heading_and_the_odometry_by_bias_times_t",)),
    Mutation("controller_command_not_clipped", "mjx_quad/deploy/controller.py",
             "out = np.clip(c, lo, hi)", "out = c",
             ("tests/test_commands.py::test_the_controller_follows_the_command_and_clips_it_to_the_trained_ranges",)),
    Mutation("heading_yaw_drops_the_xy_term", "mjx_quad/sim/observation.py",
             "2.0 * (w * z + x * y)", "2.0 * (w * z)",
             ("tests/test_onboard.py::test_heading_is_the_zyx_yaw_by_scipy",)),
    Mutation("onboard_speed_in_world_frame", "mjx_quad/sim/rewards.py",
             "v_fwd=c * vx + s * vy", "v_fwd=vx",
             ("tests/test_rewards.py::test_onboard_by_hand_in_the_heading_frame",)),
    Mutation("onboard_yaw_rate_reads_roll_rate", "mjx_quad/sim/rewards.py",
             "w_z=qvel[5], yaw", "w_z=qvel[3], yaw",
             ("tests/test_rewards.py::test_onboard_by_hand_in_the_heading_frame",)),
    Mutation("sway_weight_ignored", "mjx_quad/sim/rewards.py",
             " + cfg.sway_weight * terms[\"r_vy\"]", "", ("tests/test_rewards.py::test_track_by_hand",)),
    Mutation("offset_weight_ignored", "mjx_quad/sim/rewards.py",
             " + cfg.offset_weight * terms[\"r_ya\"])", ")", ("tests/test_rewards.py::test_track_by_hand",)),
    Mutation("offset_term_squares_y", "mjx_quad/sim/rewards.py",
             "return jnp.abs(x.y)", "return jnp.square(x.y)", ("tests/test_rewards.py::test_track_by_hand",)),
    Mutation("lateral_kernel_ignored", "mjx_quad/sim/rewards.py",
             "exponent = exponent + jnp.where(on, r_yo2 / jnp.square(jnp.where(on, lateral_sigma, 1.0)), 0.0)",
             "exponent = exponent",
             ("tests/test_rewards.py::test_track_by_hand",)),
    Mutation("lateral_kernel_unscaled", "mjx_quad/sim/rewards.py",
             "r_yo2 / jnp.square(jnp.where(on, lateral_sigma, 1.0))", "r_yo2",
             ("tests/test_rewards.py::test_track_by_hand",)),
    Mutation("learner_tau_from_config", "mjx_quad/agent/td3.py",
             "target_actor_params=soft_update(state.target_actor_params, actor_params, hp.tau)",
             "target_actor_params=soft_update(state.target_actor_params, actor_params, cfg.tau)",
             ("tests/test_population.py",)),
    Mutation("history_oldest_first", "mjx_quad/sim/env.py",
             'history = jnp.concatenate([state.obs[None, :self._base], state.info["history"][:-1]])',
             'history = jnp.concatenate([state.info["history"][1:], state.obs[None, :self._base]])',
             ("tests/test_history.py",)),
    Mutation("native_history_not_updated", "mjx_quad/evaluate/rollout_native.py",
             "hist = np.concatenate([obs[:, None, :base_n], hist[:, :-1]], axis=1)",
             "hist = hist",
             ("tests/test_history.py",)),
    Mutation("path_error_at_the_default_speed", "mjx_quad/sim/env.py",
             "path = data.qpos[0:1] - self.config.target_speed * data.time",
             "path = data.qpos[0:1] - 0.2 * data.time",
             ("tests/test_path_obs.py",)),
    Mutation("native_path_error_without_time", "mjx_quad/evaluate/native_robot.py",
             '"path_error": lambda: d.qpos[0:1] - self.target_speed * d.time,',
             '"path_error": lambda: d.qpos[0:1],',
             ("tests/test_path_obs.py",)),
    Mutation("cpu_preset_env_dropped", "mjx_quad/train/presets.py",
             'out["env"].update(CPU_ENV.get(name, {}))', "pass",
             ("tests/test_presets.py",)),
    Mutation("unrolled_actor_step_on_the_first_batch", "mjx_quad/agent/td3.py",
             "s, (a_loss, a_norm) = _actor_step(s, blk.obs[d - 1], nets, cfg, hp_r)",
             "s, (a_loss, a_norm) = _actor_step(s, blk.obs[0], nets, cfg, hp_r)",
             ("tests/test_td3.py::test_updates_scan_without_cond_is_the_cond_path_over_calls_sizes_delays_and_a_vmap",)),
    Mutation("policy_average_at_tau", "mjx_quad/agent/td3.py",
             "avg = soft_update(avg, actor_params, cfg.actor_avg)",
             "avg = soft_update(avg, actor_params, hp.tau)",
             ("tests/test_td3.py::test_policy_averaging_tracks_the_actor_and_leaves_learning_alone",)),
    Mutation("gait_eval_without_the_later_onset", "mjx_quad/evaluate/gait.py",
             "    cases.append(later)", "    pass",
             ("tests/test_gait_stop.py::test_eval_cases_follow_the_training_fault",)),
    Mutation("gait_eval_without_double_faults", "mjx_quad/evaluate/gait.py",
             "if pairs.trains_pairs(cfg) else [])", "if False else [])",
             ("tests/test_gait_pairs.py::test_double_cases_cover_every_pair_class_twice",)),
    Mutation("gait_pairs_ignore_the_one_leg_cap", "mjx_quad/evaluate/pairs.py",
             "return min(cfg.max_joints, len(legs)) >= 2", "return cfg.max_joints >= 2",
             ("tests/test_gait_pairs.py::test_single_joint_runs_keep_their_25_cases",)),
    Mutation("gait_pairs_drawn_with_repeats", "mjx_quad/evaluate/pairs.py",
             "size=per_class, replace=False)", "size=per_class, replace=True)",
             ("tests/test_gait_pairs.py",)),
    Mutation("gait_pair_class_success_is_its_worst", "mjx_quad/evaluate/gait.py",
             'out[f"double/{name}/success"] = float(np.mean(', 'out[f"double/{name}/success"] = float(np.min(',
             ("tests/test_gait_pairs.py::test_summary_per_pair_class_and_the_stop",)),
    Mutation("fault_mix_reads_the_double_faults", "mjx_quad/train/fault_mix.py",
             "  success = matrix_success(success)", "  success = np.asarray(success, np.float64)",
             ("tests/test_gait_pairs.py::test_fault_mix_reads_the_single_fault_matrix_alone",)),
    Mutation("gait_score_ignores_the_com_path", "mjx_quad/evaluate/gait.py",
             'return (s["min_success"], s["mean_success"], -c if np.isfinite(c) else -np.inf)',
             'return (s["min_success"], s["mean_success"])',
             ("tests/test_gait_stop.py::test_com_deviation_breaks_ties_in_success",)),
    Mutation("gait_com_against_the_wrong_robot", "mjx_quad/evaluate/gait.py",
             "dev = jnp.max(jnp.abs(xy - xy[:, self.healthy][:, None]), axis=0)",
             "dev = jnp.max(jnp.abs(xy - xy[:, self.healthy, ::-1][:, None]), axis=0)",
             ("tests/test_gait_stop.py::test_standing_robot_succeeds_at_zero_target_speed",)),
    Mutation("peers_common_below_an_untrained_start", "benchmarks/peer_curves.py",
             'if bests and min(bests) > max(starts):', "if bests:",
             ("tests/test_benchmarks.py::test_peer_common_return_lies_above_every_start",)),
    Mutation("peers_ours_track_reward_without_the_path_error", "benchmarks/peer_ours.py",
             "drop_env = OBS_FIELDS + (TRACK_FIELDS if", "drop_env = OBS_FIELDS + (() if",
             ("tests/test_benchmarks.py::test_peer_time_to_gait_and_ours_recipe",)),
    Mutation("peers_ours_step0_point_at_a_later_step", "benchmarks/peer_ours.py",
             "      curve.record(t_end, 0, m, say)", "      curve.record(t_end, it * steps_per_iter, m, say)",
             ("tests/test_benchmarks.py::test_ours_train_first_judges_the_untrained_policy_beside_training",)),
    Mutation("peers_ours_gpu_start_evaluates_first", "benchmarks/peer_ours.py",
             'return "train_first" if smoke or has_gpu else "eval_first"',
             'return "train_first" if smoke else "eval_first"',
             ("tests/test_benchmarks.py::test_ours_start_mode_defaults_to_training_first_on_a_gpu_and_in_smoke_runs",)),
    Mutation("train_first_first_epoch_ends_before_the_step0_eval", "benchmarks/peer_ours.py",
             "        if beside is not None:\n          continue\n", "        if beside is not None:\n          pass\n",
             ("tests/test_benchmarks.py::test_ours_train_first_judges_the_untrained_policy_beside_training",)),
    Mutation("initial_policy_from_another_key", "mjx_quad/train/trainer.py",
             "td3.policy_params(self._init_agent(jax.random.split(key, 4)[0]))",
             "td3.policy_params(self._init_agent(jax.random.split(key, 4)[1]))",
             ("tests/test_training.py::test_initial_policy_is_the_policy_init_holds",)),
    Mutation("trainer_ignores_xla_options", "mjx_quad/train/trainer.py",
             "jit = functools.partial(jax.jit, compiler_options=self.compiler_options)", "jit = jax.jit",
             ("tests/test_xla_options.py::test_trainer_compiles_its_own_jits_with_the_options",)),
    Mutation("sharded_iteration_drops_xla_options", "mjx_quad/train/distributed.py",
             "out_shardings=(shardings, rep), donate_argnums=0, compiler_options=opts)",
             "out_shardings=(shardings, rep), donate_argnums=0)",
             ("tests/test_xla_options.py::test_trainer_compiles_its_own_jits_with_the_options",)),
    Mutation("xla_options_unchecked", "mjx_quad/xla_options.py",
             "  if not options:\n    return\n  import jax", "  if True:\n    return\n  import jax",
             ("tests/test_xla_options.py",)),
    Mutation("peers_drop_ours_xla_options", "benchmarks/peers.py",
             '        train["xla_options"] = tuple(ours_xla_options)', '        pass',
             ("tests/test_benchmarks.py::test_smoke_run_writes_every_row",)),
    Mutation("runner_never_compiles_beside_init", "mjx_quad/train/runner.py",
             "  if compiles_beside_init(multi_process, resume, mesh.size):\n",
             "  if False:\n",
             ("tests/test_links.py::test_iteration_compiled_beside_init_trains_as_compiled_when_first_called",)),
    Mutation("runner_compiles_beside_init_on_the_cpu_too", "mjx_quad/train/runner.py",
             'return not (multi_process or resume or num_devices > 1) and jax.default_backend() != "cpu"',
             "return not (multi_process or resume or num_devices > 1)",
             ("tests/test_links.py::test_compile_beside_init_is_for_fresh_one_device_runs_off_the_cpu",)),
    Mutation("runner_compiles_beside_a_resume", "mjx_quad/train/runner.py",
             "return not (multi_process or resume or num_devices > 1)",
             "return not (multi_process or num_devices > 1)",
             ("tests/test_links.py::test_compile_beside_init_is_for_fresh_one_device_runs_off_the_cpu",)),
    Mutation("peer_eval_gait_compiled_serially_anyway", "benchmarks/peer_gait.py",
             'if self.compile_parts == "parallel" and self._gait_exe is None:',
             'if False and self.compile_parts == "parallel" and self._gait_exe is None:',
             ("tests/test_benchmarks.py::test_peer_evaluator_compiles_each_eval_once",)),
    Mutation("peer_eval_gait_recompiled_after_its_parallel_compile", "benchmarks/peer_gait.py",
             "out = (self._gait_exe or self._gait_run)(params, self.gait.inputs)",
             "out = self._gait_run(params, self.gait.inputs)",
             ("tests/test_benchmarks.py::test_peer_evaluator_compiles_each_eval_once",)),
    Mutation("yardstick_compiles_serially_on_a_gpu_by_default", "benchmarks/peer_gait.py",
             'return "parallel" if has_gpu else "serial"', 'return "serial"',
             ("tests/test_benchmarks.py::test_yardstick_compiles_its_parts_in_parallel_by_default_on_a_gpu_only",)),
    Mutation("peers_ignore_the_default_eval_compile", "benchmarks/peers.py",
             "eval_compile = peer_gait.default_compile_parts(eval_compile)",
             'eval_compile = "serial"',
             ("tests/test_benchmarks.py::test_smoke_run_writes_every_row",)),
    Mutation("split_iteration_compiles_its_parts_one_after_the_other", "mjx_quad/train/trainer.py",
             "      collect = self.collect.lower(shapes).compile()",
             "      collect = (learn.join(), self.collect.lower(shapes).compile())[1]",
             ("tests/test_links.py::test_split_iteration_compiles_its_parts_side_by_side_and_trains_as_the_one_jit",)),
    Mutation("split_iteration_called_lazily_skips_learn", "mjx_quad/train/trainer.py",
             "    return collect_learn.run_parts(self.collect, self.learn, ts)",
             "    return collect_learn.run_parts(self.collect, lambda t: (t, {}), ts)",
             ("tests/test_links.py::test_split_iteration_called_lazily_computes_the_one_jit_for_a_population",)),
    Mutation("split_iteration_learn_not_over_the_members", "mjx_quad/train/trainer.py",
             "      self.learn = jit(members_of(self._learn), donate_argnums=0)",
             "      self.learn = jit(self._learn, donate_argnums=0)",
             ("tests/test_links.py::test_split_iteration_called_lazily_computes_the_one_jit_for_a_population",)),
    Mutation("split_iteration_on_several_devices", "mjx_quad/train/trainer.py",
             "      if num_shards > 1:\n        raise ValueError(f\"split_iteration",
             "      if False:\n        raise ValueError(f\"split_iteration",
             ("tests/test_links.py::test_split_iteration_is_for_one_device",)),
    Mutation("peers_drop_the_split_iteration", "benchmarks/peers.py",
             '        train["split_iteration"] = True', '        pass',
             ("tests/test_benchmarks.py::test_smoke_run_writes_every_row",)),
    Mutation("brax_peers_drop_the_eval_compile", "benchmarks/peers.py",
             "with peer_gait.evaluators(gait, eval_compile):", "with peer_gait.evaluators(gait):",
             ("tests/test_benchmarks.py::test_smoke_run_writes_every_row",)),
    Mutation("peer_seeds_mix_eval_compiles", "benchmarks/peer_seeds.py",
             '_one([{"eval_compile": row.get("config", {}).get("eval_compile", "serial")} for row in rows], "eval_compile")',
             "pass",
             ("tests/test_benchmarks.py::test_peer_seeds_gives_each_methods_spread_and_ratios_within_each_run",)),
    Mutation("train_first_compiles_the_iteration_after_init", "benchmarks/peer_ours.py",
             "      ahead = background.Background(trainer.compile_iteration, shapes)\n"
             "    except BaseException:\n      beside.join()\n      raise\n"
             "  try:\n    ts = trainer.init(jax.random.PRNGKey(seed))\n",
             "    except BaseException:\n      beside.join()\n      raise\n"
             "  try:\n    ts = trainer.init(jax.random.PRNGKey(seed))\n"
             "    if start == \"train_first\":\n"
             "      ahead = background.Background(trainer.compile_iteration, shapes)\n",
             ("tests/test_benchmarks.py::test_ours_train_first_judges_the_untrained_policy_beside_training",)),
    Mutation("peer_eval_state_left_uncommitted", "benchmarks/peer_gait.py",
             "    self._eval_state_to_donate = jax.device_put(self._eval_state_to_donate, jax.local_devices()[0])\n",
             "", ("tests/test_benchmarks.py::test_peer_evaluator_compiles_each_eval_once",)),
    Mutation("merged_peers_keep_a_calls_own_times", "benchmarks/peer_curves.py",
             "out += [dict({k: v for k, v in r.items() if not level(k)}, **{k: v for k, v in m.items() if level(k)})",
             "out += [dict(r, **{k: v for k, v in m.items() if level(k)})",
             ("tests/test_benchmarks.py::test_merge_peers_compares_runs_of_two_calls_as_one",)),
    Mutation("impl_ratio_upside_down", "benchmarks/impl_ratio.py",
             '"jax": rj[k], "warp": rw[k], "ratio": rw[k] / rj[k]}', '"jax": rj[k], "warp": rw[k], "ratio": rj[k] / rw[k]}',
             ("tests/test_benchmarks.py::test_impl_ratio_compares_a_jax_and_a_warp_run_row_by_row",)),
    Mutation("impl_ratio_compares_other_workloads", "benchmarks/impl_ratio.py",
             "if k not in FREE_OPTIONS}", "if k in FREE_OPTIONS}",
             ("tests/test_benchmarks.py::test_impl_ratio_compares_a_jax_and_a_warp_run_row_by_row",)),
    Mutation("bench_flags_unchecked", "benchmarks/run.py",
             "      if v is not None and (v <= 0.0 if", "      if False and (v <= 0.0 if",
             ("tests/test_benchmarks.py::test_run_refuses_counts_and_budgets_below_their_least",)),
    Mutation("peers_seed_not_passed_on", "benchmarks/peers.py",
             "return [dict(r, budget_s=budget_s, seed=seed) for r in compare(", "return [dict(r, budget_s=budget_s, seed=0) for r in compare(",
             ("tests/test_benchmarks.py::test_smoke_run_writes_every_row",)),
    Mutation("common_sh_ends_with_ls_status", "benchmarks/gpu/common.sh",
             "if ls -d .warp[0-9]* > /dev/null 2>&1; then bash benchmarks/gpu/warp_parts.sh stash; fi",
             "ls -d .warp[0-9]* > /dev/null 2>&1 && bash benchmarks/gpu/warp_parts.sh stash",
             ("tests/test_gpu_scripts.py::test_common_sh_ends_with_status_0_so_that_the_work_after_it_runs",)),
    # ---------------------------------------------------------------- detector weights, benchmark JSON
    Mutation("policy_detector_weights_ignored", "mjx_quad/detect/detector.py",
             "return own if os.path.isfile(own) else detect_net.WEIGHTS", "return detect_net.WEIGHTS",
             ("tests/test_detect_eval.py::test_a_policys_own_detector_weights_are_used",)),
    Mutation("eval_detect_ignores_detector_config", "eval.py",
             "m = detect_eval.evaluate(data, lp.meta, config=det_config)", "m = detect_eval.evaluate(data, lp.meta)",
             ("tests/test_detect_eval.py::test_a_policys_own_detector_weights_are_used",)),
    Mutation("bench_json_only_at_the_end", "benchmarks/suites.py",
             "    self.rows.append(r)\n    self.save(complete=False)", "    self.rows.append(r)",
             ("tests/test_benchmarks.py::test_json_keeps_every_row_so_far",)),
    Mutation("track_flags_ignored_under_the_seed_reward", "train.py",
             "    if typed is not None and typed != default:", "    if False:",
             ("tests/test_presets.py::test_track_reward_flags_under_another_reward_are_an_error",)),
    Mutation("learning_curve_plots_dx_as_dy", "benchmarks/learning_curve.py",
             '("com_dy_mm", "s--", "y")', '("com_dx_mm", "s--", "y")',
             ("tests/test_ship_policy.py::test_learning_curve_of_a_population_has_one_line_per_learner",)),
    Mutation("precise_preset_stops_at_the_gait", "mjx_quad/train/presets.py",
             'dict(FAST["train"], gait_consecutive=1000,', 'dict(FAST["train"], gait_consecutive=2,',
             ("tests/test_presets.py::test_precise_preset_is_fast_with_the_measured_track_recipe",)),
    Mutation("compile_cache_dir_not_set", "mjx_quad/train/compile_cache.py",
             '  jax.config.update("jax_compilation_cache_dir", path)\n', "",
             ("tests/test_compile_cache.py",)),
    Mutation("warp_kernels_outside_the_compile_cache", "mjx_quad/train/compile_cache.py",
             '  os.environ.setdefault(WARP_ENV_VAR, os.path.join(path, "warp"))\n', "",
             ("tests/test_compile_cache.py::test_warp_kernels_go_to_the_cache_directory",)),
    Mutation("compile_cache_overrides_the_users_warp_path", "mjx_quad/train/compile_cache.py",
             '  os.environ.setdefault(WARP_ENV_VAR, os.path.join(path, "warp"))\n',
             '  os.environ[WARP_ENV_VAR] = os.path.join(path, "warp")\n',
             ("tests/test_compile_cache.py::test_warp_kernels_go_to_the_cache_directory",)),
    Mutation("slim_tree_off_leaves_the_index_without_the_folders", "benchmarks/gpu/slim_tree.sh",
             '    git reset -q -- $dirs\n', "",
             ("tests/test_gpu_scripts.py",)),
    Mutation("slim_tree_lets_commits_through", "benchmarks/gpu/slim_tree.sh",
             "exit 1\\n' \"$dirs\" > \"$HOOK\"", "exit 0\\n' \"$dirs\" > \"$HOOK\"",
             ("tests/test_gpu_scripts.py",)),
    Mutation("grid_median_over_the_seeds_that_met_it_only", "benchmarks/spread.py",
             'a = np.asarray([np.inf if v is None else float(v) for v in values], np.float64)',
             'a = np.asarray([float(v) for v in values if v is not None] or [np.inf], np.float64)',
             ("tests/test_benchmarks.py::test_summarize_grid_counts_seeds_without_a_gait_as_later_than_the_run",)),
    Mutation("throughput_rows_flag_ignored", "benchmarks/suites.py",
             "        if name in only:", "        if name in THROUGHPUT_ROWS:",
             ("tests/test_benchmarks.py::test_throughput_rows_flag_runs_only_the_rows_named",)),
    Mutation("peer_seeds_ratio_bound_by_ours_own_run", "benchmarks/peer_seeds.py",
             'return {"value": a / peer["wall_s"], "bound": "<"}', 'return {"value": a / ours["wall_s"], "bound": "<"}',
             ("tests/test_benchmarks.py::test_peer_seeds_gives_each_methods_spread_and_ratios_within_each_run",)),
    Mutation("median_bounds_takes_an_upper_bound_as_its_value", "benchmarks/peer_seeds.py",
             'lo = [x["value"] if x["bound"] in ("=", ">") else 0.0', 'lo = [x["value"] if x["bound"] in ("=", ">", "<") else 0.0',
             ("tests/test_benchmarks.py::test_peer_seeds_gives_each_methods_spread_and_ratios_within_each_run",)),
    Mutation("median_bounds_caps_a_lower_bound_at_its_value", "benchmarks/peer_seeds.py",
             'hi = [x["value"] if x["bound"] in ("=", "<") else np.inf', 'hi = [x["value"] if x["bound"] in ("=", "<", ">") else np.inf',
             ("tests/test_benchmarks.py::test_peer_seeds_gives_each_methods_spread_and_ratios_within_each_run",)),
    Mutation("grid_rate_counts_the_evals_records", "benchmarks/gpu/summarize_grid.py",
             'train = [r for r in recs if not r.get("eval")]', 'train = recs',
             ("tests/test_benchmarks.py::test_summarize_grid_counts_seeds_without_a_gait_as_later_than_the_run",)),
    Mutation("recipe_grid_runs_before_checking_every_variant", "benchmarks/gpu/recipe_grid.sh",
             "for v in \"${VS[@]}\"; do  # every variant checked before the first one runs\n", "for v in; do\n",
             ("tests/test_gpu_scripts.py::test_recipe_grid_runs_each_variant_through_main_job_with_its_flags",)),
    Mutation("evals_by_steps_only_at_exact_multiples", "mjx_quad/train/runner.py",
             "eval_due = env_steps // tc.eval_every_steps > (env_steps - steps_per_iter) // tc.eval_every_steps",
             "eval_due = env_steps % tc.eval_every_steps == 0",
             ("tests/test_links.py::test_evals_by_env_steps_land_where_the_iterations_cross_each_multiple",)),
    Mutation("merged_peers_keep_each_calls_env_steps_to_common", "benchmarks/peer_curves.py",
             'level = lambda k: k.startswith(("time_to_", "env_steps_to_")) or k.endswith("_return")',
             'level = lambda k: k.startswith("time_to_") or k.endswith("_return")',
             ("tests/test_benchmarks.py::test_merge_peers_compares_runs_of_two_calls_as_one",)),
    Mutation("recipe_grid_hides_a_failed_variant", "benchmarks/gpu/recipe_grid.sh",
             '    || failed="$failed$name "\n', '    || true\n',
             ("tests/test_gpu_scripts.py::test_recipe_grid_runs_each_variant_through_main_job_with_its_flags",)),
    Mutation("nstep_stride_ignores_the_shards", "mjx_quad/train/iteration.py",
             "replay.sample_nstep(b, k, shape, n, tc.num_envs // S, hp.gamma)",
             "replay.sample_nstep(b, k, shape, n, tc.num_envs, hp.gamma)",
             ("tests/test_nstep.py",)),
    Mutation("nstep_uses_the_configs_gamma", "mjx_quad/train/iteration.py",
             "replay.sample_nstep(b, k, shape, n, tc.num_envs // S, hp.gamma)",
             "replay.sample_nstep(b, k, shape, n, tc.num_envs // S, t.td3_config.gamma)",
             ("tests/test_nstep.py",)),
    Mutation("nstep_target_discounts_one_step", "mjx_quad/agent/td3.py",
             "discount = hp.gamma if batch.steps is None else hp.gamma ** batch.steps",
             "discount = hp.gamma",
             ("tests/test_replay.py::test_td3_target_discounts_by_the_steps_summed",)),
    Mutation("nstep_sums_across_episode_ends", "mjx_quad/agent/replay.py",
             "used = ((ended_before == 0) & (ages >= 0)).astype(jnp.float32)",
             "used = (ages >= 0).astype(jnp.float32)",
             ("tests/test_replay.py",)),
    Mutation("nstep_next_row_is_the_next_robot", "mjx_quad/agent/replay.py",
             "ages = age[..., None] - j * stride", "ages = age[..., None] - j",
             ("tests/test_replay.py",)),
    Mutation("named_unwritable_cache_silently_off", "mjx_quad/train/compile_cache.py",
             "      if arg is not None:\n", "      if False:\n",
             ("tests/test_compile_cache.py::test_named_directory_that_cannot_be_written_is_a_one_line_error",)),
    Mutation("learner_population_rate_counts_one_learner", "benchmarks/learner.py",
             "  ups = P * G / m.call_s", "  ups = G / m.call_s",
             ("tests/test_benchmarks.py::test_learner_rows_count_flops_and_population",)),
    Mutation("eval_line_prints_nan_speed", "mjx_quad/train/run_log.py",
             "if math.isfinite(s[c + '/speed'])", "if True",
             ("tests/test_run_log.py",)),
    Mutation("warp_init_prints_the_missing_driver", "mjx_quad/sim/mjx_impl.py",
             "    _quiet_import.warp_init(warp)\n", "    warp.init()\n",
             ("tests/test_warp.py::test_warp_start_prints_nothing",)),
    # ---------------------------------------------------------------- the end of the main job
    Mutation("final_eval_never_runs", "train.py",
             "if args.final_eval and not", "if False and not",
             ("tests/test_training.py::test_train_cli_writes_metrics_checkpoint_policy_and_resumes",)),
    Mutation("final_eval_verdict_ignores_falls", "mjx_quad/train/final_eval.py",
             'not r["fell"] and abs(', "abs(",
             ("tests/test_final_eval.py",)),
    Mutation("final_eval_speed_rule_one_sided", "mjx_quad/train/final_eval.py",
             'abs(r["mean_speed_mps"] - target_speed)', '(r["mean_speed_mps"] - target_speed)',
             ("tests/test_final_eval.py",)),
    # ---------------------------------------------------------------- nothing lost (issue 53)
    Mutation("guard_never_restores", "mjx_quad/train/guard.py",
             "ok = all_finite(agent) & all_finite(", "ok = jnp.bool_(True) | all_finite(",
             ("tests/test_divergence.py", "-k", "not slow and check")),
    Mutation("guard_ignores_the_losses", "mjx_quad/train/guard.py",
             "ok = all_finite(agent) & all_finite({k: update_metrics[k] for k in LOSSES if k in update_metrics})",
             "ok = all_finite(agent)",
             ("tests/test_divergence.py::test_check_keeps_finite_updates_and_restores_the_last_finite_state",)),
    Mutation("guard_streak_never_reset", "mjx_quad/train/guard.py",
             "streak = jnp.where(ok, 0, guard.streak + 1)", "streak = guard.streak + bad",
             ("tests/test_divergence.py::test_check_keeps_finite_updates_and_restores_the_last_finite_state",)),
    Mutation("guard_last_finite_never_moves", "mjx_quad/train/guard.py",
             "guard = GuardState(last_finite=kept,", "guard = GuardState(last_finite=guard.last_finite,",
             ("tests/test_divergence.py::test_check_keeps_finite_updates_and_restores_the_last_finite_state",)),
    Mutation("prune_ignores_the_readable_checkpoint", "mjx_quad/train/checkpoint.py",
             "    if s != protect:\n", "    if True:\n",
             ("tests/test_resume.py::test_pruning_never_removes_the_newest_readable_checkpoint",)),
    Mutation("checkpoint_save_overwrites", "mjx_quad/train/checkpoint.py",
             "  if os.path.exists(path):\n    raise CheckpointError(", "  if False:\n    raise CheckpointError(",
             ("tests/test_resume.py::test_a_checkpoint_write_that_fails_part_way_leaves_the_previous_one_intact",)),
    Mutation("failed_policy_export_not_put_back", "mjx_quad/train/run_dir.py",
             "    recover_policy(path)  # a failure", "    pass  # a failure",
             ("tests/test_resume.py", "-k", "policy_export_that_fails")),
    Mutation("resume_stops_at_a_corrupt_checkpoint", "mjx_quad/train/run_dir.py",
             "      reasons.append((step, str(e)))", "      raise",
             ("tests/test_resume.py::test_resume_goes_past_a_corrupt_checkpoint_and_from_a_chosen_one",)),
    Mutation("run_lock_not_exclusive", "mjx_quad/train/run_lock.py",
             "      fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)\n    except OSError as e:",
             "      fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)\n    except OSError as e:",
             ("tests/test_run_lock.py::test_a_second_holder_is_refused_naming_pid_and_host_and_a_dead_ones_lock_is_taken_over",)),
    Mutation("run_lock_takeover_not_said", "mjx_quad/train/run_lock.py",
             'if prev and prev.get("pid") != os.getpid():', "if False:",
             ("tests/test_run_lock.py::test_a_second_holder_is_refused_naming_pid_and_host_and_a_dead_ones_lock_is_taken_over",)),
    Mutation("guard_worst_streak_is_the_current_one", "mjx_quad/train/guard.py",
             "worst=jnp.maximum(guard.worst, streak))", "worst=streak)",
             ("tests/test_divergence.py::test_check_keeps_finite_updates_and_restores_the_last_finite_state",)),
    Mutation("guard_stop_ignores_max_restores", "mjx_quad/train/guard.py",
             'rec["guard/worst_streak"], np.float64)) >= max_restores', 'rec["guard/worst_streak"], np.float64)) >= 0',
             ("tests/test_divergence.py::test_report_says_who_was_restored_and_stops_when_every_learner_diverged",)),
    # ---------------------------------------------------------------- robustness suite (issue 52)
    Mutation("native_latency_ignored", "mjx_quad/evaluate/perturb.py",
             "return (k * substeps + i - latency) // substeps", "return k",
             (RB, "-k", "latency and not cli")),
    Mutation("native_latency_in_control_steps", "mjx_quad/evaluate/perturb.py",
             "return (k * substeps + i - latency) // substeps", "return k - -(-latency // substeps)",
             (RB, "-k", "latency and not cli")),
    Mutation("native_motor_strength_ignored", "mjx_quad/evaluate/native_robot.py",
             'return tau if draw is None else tau * draw["motor_strength"]', "return tau",
             (f"{RB}::test_motor_strength_and_gain_error_scale_the_pd_torque",)),
    Mutation("native_kp_error_ignored", "mjx_quad/evaluate/native_robot.py",
             '(self.kp * draw["kp_scale"], self.kd * draw["kd_scale"])', '(self.kp, self.kd * draw["kd_scale"])',
             (f"{RB}::test_motor_strength_and_gain_error_scale_the_pd_torque",)),
    Mutation("native_friction_on_every_column", "mjx_quad/evaluate/perturb.py",
             'm.geom_friction[:, 0] *= draw["friction"]', 'm.geom_friction[:] *= draw["friction"]',
             (f"{RB}::test_model_fields_follow_the_draw",)),
    Mutation("native_subtree_mass_stale", "mjx_quad/evaluate/perturb.py",
             "m.body_subtreemass[:] = subtree_mass(m)", "pass",
             (f"{RB}::test_model_fields_follow_the_draw",)),
    Mutation("native_inertia_not_scaled", "mjx_quad/evaluate/perturb.py",
             'm.body_inertia[:] *= draw["mass_scale"]', "pass",
             (f"{RB}::test_model_fields_follow_the_draw",)),
    Mutation("native_sensor_noise_dropped", "mjx_quad/evaluate/native_robot.py",
             "return m if noise is None else perturb.add_noise(noise[0], noise[1], m)", "return m",
             (f"{RB}::test_sensor_noise_is_on_the_measured_values_and_in_the_history",)),
    Mutation("native_push_not_applied", "mjx_quad/evaluate/rollout_native.py",
             "d.qvel[0:2] += kick", "pass",
             (f"{RB}::test_push_kicks_the_torso_once_by_its_speed",)),
    Mutation("push_window_ignored", "mjx_quad/evaluate/perturb.py",
             "if p.push_window_s is not None:\n    return", "if False:\n    return",
             (f"{RB}::test_push_kicks_the_torso_once_by_its_speed",)),
    Mutation("rough_floor_not_centred", "mjx_quad/evaluate/perturb.py",
             'g.pos = [g.pos[0], g.pos[1], g.pos[2] - r["bump_m"] / 2]', "pass",
             (f"{RB}::test_hfield_floor_recipe",)),
    Mutation("rough_floor_domes_not_sunk", "mjx_quad/evaluate/perturb.py",
             'pos=[x + jx, y + jy, f.pos[2] + h - r["radius_m"]]', "pos=[x + jx, y + jy, f.pos[2] + h]",
             (f"{RB}::test_rough_floor_recipe",)),
    Mutation("robustness_mid_onset_not_applied", "mjx_quad/evaluate/robustness.py",
             "at = np.where(late, np.tile(mid, len(specs))[:, None], on)", "at = on",
             (f"{RB}::test_cases_and_their_onsets",)),
    Mutation("robustness_worst_case_is_the_best", "mjx_quad/evaluate/robustness.py",
             'worst = min(cells, key=lambda k: (cells[k]["no_fall"], cells[k]["mean_speed_mps"]))',
             'worst = max(cells, key=lambda k: (cells[k]["no_fall"], cells[k]["mean_speed_mps"]))',
             (f"{RB}::test_variant_summary_by_hand",)),
    Mutation("robustness_scalar_range_accepted", "mjx_quad/evaluate/robustness.py",
             "if scalar and len(nums) != 1:", "if False:",
             (RB, "-k", "malformed")),
    Mutation("eval_scenario_from_one_start", "eval.py",
             "noise = lp.env_config.init_noise if args.init_noise is None else args.init_noise  # N starts, not one",
             "noise = 0.0 if args.init_noise is None else args.init_noise",
             (f"{RB}::test_eval_cli_episodes_are_different_starts",)),
    Mutation("mjx_push_time_not_set", "mjx_quad/evaluate/rollout_mjx.py",
             'state = state.replace(info=dict(state.info, dr=dict(state.info["dr"], push_t=push_t)))', "pass",
             (f"{RB}::test_mjx_matches_native_under_a_fixed_draw",)),
    Mutation("mjx_com_of_the_nominal_model", "mjx_quad/evaluate/rollout_mjx.py",
             "m = env.mjx_model if dr is None else randomize.model(env.mjx_model, dr, torso, dadr)",
             "m = env.mjx_model",
             (f"{RB}::test_mjx_matches_native_under_a_fixed_draw",)),
]


def apply(root: str, m: Mutation) -> None:
  path = os.path.join(root, m.file)
  with open(path) as f:
    src = f.read()
  n = src.count(m.old)
  if n != 1:
    raise RuntimeError(f"mutation {m.name!r}: the old text occurs {n} times in {m.file} (expected exactly 1):\n"
                       f"  {m.old!r}")
  with open(path, "w") as f:
    f.write(src.replace(m.old, m.new))


def check_all(root: str = REPO) -> List[str]:
  """Problems with the list against the tree at `root` (old text not found exactly once)."""
  problems = []
  for m in MUTATIONS:
    with open(os.path.join(root, m.file)) as f:
      n = f.read().count(m.old)
    if n != 1:
      problems.append(f"{m.name}: old text occurs {n} times in {m.file}")
  names = [m.name for m in MUTATIONS]
  if len(set(names)) != len(names):
    problems.append("duplicate mutation names")
  return problems


def run_one(m: Mutation, keep: bool = False) -> Tuple[str, float, str]:
  """-> (verdict 'caught' | 'SURVIVED' | 'ERROR', seconds, pytest output tail)."""
  tmp = tempfile.mkdtemp(prefix=f"mjxq-mut-{m.name}-")
  t0 = time.time()
  try:
    root = os.path.join(tmp, "repo")
    shutil.copytree(REPO, root, ignore=IGNORE, symlinks=True)
    apply(root, m)
    env = dict(os.environ, PYTHONPATH=root, PYTHONDONTWRITEBYTECODE="1")
    env.pop("MJX_QUAD_MUTATIONS", None)  # never recurse
    # -n 0: in-process (with xdist workers, -x ends in exit status 2, "interrupted", not 1)
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-n", "0", "-p", "no:cacheprovider", *m.tests]
    # guard: the copy's package is the one imported
    probe = subprocess.run([sys.executable, "-c", "import mjx_quad, os; print(os.path.realpath(mjx_quad.__file__))"],
                           cwd=root, env=env, capture_output=True, text=True)
    if not probe.stdout.strip().startswith(os.path.realpath(root)):
      return "ERROR", time.time() - t0, f"mjx_quad imported from {probe.stdout.strip()!r}, not the copy\n{probe.stderr}"
    r = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
    out = (r.stdout + r.stderr)[-3000:]
    verdict = {0: "SURVIVED", 1: "caught"}.get(r.returncode, "ERROR")
    return verdict, time.time() - t0, f"(pytest exit {r.returncode})\n{out}"
  finally:
    if not keep:
      shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("names", nargs="*", help="run only these mutations")
  p.add_argument("--list", action="store_true", help="list the mutations and their covering tests")
  p.add_argument("--check", action="store_true", help="only check that every old text matches once")
  p.add_argument("--keep", action="store_true", help="keep the temporary copies")
  p.add_argument("-v", "--verbose", action="store_true", help="print pytest's output for every mutation")
  args = p.parse_args(argv)
  if args.list:
    for m in MUTATIONS:
      print(f"{m.name:48s} {m.file:22s} {' '.join(m.tests)}")
    return 0
  problems = check_all()
  if problems:
    print("mutation list does not match the tree:\n  " + "\n  ".join(problems), file=sys.stderr)
    return 2
  if args.check:
    print(f"{len(MUTATIONS)} mutations, every old text found exactly once")
    return 0
  unknown = set(args.names) - {m.name for m in MUTATIONS}
  if unknown:
    print(f"unknown mutations: {sorted(unknown)}", file=sys.stderr)
    return 2
  todo = [m for m in MUTATIONS if not args.names or m.name in args.names]
  bad = []
  t_all = time.time()
  for i, m in enumerate(todo, 1):
    verdict, secs, out = run_one(m, keep=args.keep)
    print(f"[{i}/{len(todo)}] {verdict:8s} {secs:6.1f}s  {m.name}", flush=True)
    if verdict != "caught":
      bad.append(m.name)
    if verdict != "caught" or args.verbose:
      print("    " + out.replace("\n", "\n    "), flush=True)
  print(f"{len(todo) - len(bad)}/{len(todo)} mutations caught in {time.time() - t_all:.0f}s"
        + (f"; not caught: {', '.join(bad)}" if bad else ""))
  return 1 if bad else 0


if __name__ == "__main__":
  sys.exit(main())
