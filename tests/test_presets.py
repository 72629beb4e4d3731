"""The recipes train.py resolves (`configs_from_args`: dataclass defaults < preset < flags),
checked against the numbers written down by hand: the seed paper's Table 1 for `--preset seed`,
presets.py's documented `fast` recipe for the default."""
from __future__ import annotations

import importlib.util
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def train_cli():
  spec = importlib.util.spec_from_file_location("train_cli_presets", os.path.join(ROOT, "train.py"))
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod


def _configs(cli, argv, has_gpu):
  return cli.configs_from_args(cli.build_parser().parse_args(argv), has_gpu)[:3]


@pytest.mark.parametrize("has_gpu", [True, False])
def test_seed_preset_is_table_1(train_cli, has_gpu):
  env, td3, train = _configs(train_cli, ["--preset", "seed"], has_gpu)
  # Table 1: actor lr 4e-4, critic lr 2e-3, tau 0.001, target-noise clip 0.5, 400 steps of 25 ms,
  # 25 N*m, +-45 deg, 20,000 episodes; the seed reward K = (1, -20, -50, 25) without a fall penalty
  assert (td3.actor_lr, td3.critic_lr, td3.tau, td3.target_noise_clip) == (4e-4, 2e-3, 0.001, 0.5)
  assert td3.exploration == "ou" and td3.actor_avg == 0.0  # the online actor is the policy
  assert (env.episode_steps, env.control_dt, env.torque_limit, env.action_range_deg) == (400, 0.025, 25.0, 45.0)
  assert env.reward == "seed" and tuple(env.reward_weights) == (1.0, -20.0, -50.0, 25.0) and env.fall_penalty == 0.0
  assert env.fault == "FR_knee:free"
  assert train.max_episodes == 20_000


@pytest.mark.parametrize("has_gpu", [True, False])
def test_fast_preset_is_the_default_and_flags_win(train_cli, has_gpu):
  env, td3, train = _configs(train_cli, [], has_gpu)
  assert (td3.tau, td3.gamma, td3.exploration, td3.sigma_min, td3.sigma_max) == (0.05, 0.97, "mixed", 0.05, 0.5)
  assert tuple(env.reward_weights) == (5.0, -20.0, -50.0, 25.0) and env.fall_penalty == -10.0
  assert env.fault == "FR_knee:free@0..12"
  # the track reward with the path error observed, no fault flags and the sway penalty; its path
  # kernel 1 cm x 2 cm on a GPU (met the gait as fast as the seed reward, 8x / 4x closer to the
  # healthy path), 5 cm in x alone CPU-sized (README, "Results")
  assert (env.reward, env.observe_path, env.observe_fault, env.sway_weight) == ("track", True, False, -5.0)
  assert (env.track_sigma, env.lateral_sigma) == ((0.01, 0.02) if has_gpu else (0.05, None))
  assert td3.actor_hidden == (256, 256) and td3.critic_hidden == ((512, 512) if has_gpu else (256, 256))
  assert td3.actor_avg == (0.0 if has_gpu else 0.001)  # averaging helped on the CPU, lagged on an H100
  assert (train.num_envs, train.batch_size, train.updates_per_iter, train.max_time_s) == (
      (2048, 16384, 32, 600.0) if has_gpu else (32, 256, 16, 3600.0))
  # explicit flags override the preset
  env, td3, train = _configs(train_cli, ["--reward-weights", "1,-20,-50,25", "--tau", "0.01",
                                         "--num-envs", "64"], has_gpu)
  assert tuple(env.reward_weights) == (1.0, -20.0, -50.0, 25.0) and td3.tau == 0.01 and train.num_envs == 64
  env = _configs(train_cli, ["--reward", "seed", "--observe-path", "0", "--observe-fault", "1",
                             "--sway-weight", "0"], has_gpu)[0]
  assert (env.reward, env.observe_path, env.observe_fault, env.sway_weight) == ("seed", False, True, 0.0)


@pytest.mark.parametrize("has_gpu", [True, False])
def test_track_reward_flags_under_another_reward_are_an_error(train_cli, has_gpu):
  # a 2026-12-21 GPU call passed --track-sigma 0.01 --lateral-sigma 0.02 to the GPU default (the
  # seed reward) and got the default back: such a flag must name itself instead of being ignored
  for argv, flag in ((["--reward", "seed", "--track-sigma", "0.01"], "--track-sigma 0.01"),
                     (["--reward", "matlab", "--lateral-sigma", "0.02"], "--lateral-sigma 0.02"),
                     (["--reward", "seed", "--sway-weight", "-5"], "--sway-weight -5.0"),
                     (["--reward", "seed", "--offset-weight", "-3"], "--offset-weight -3.0")):
    with pytest.raises(ValueError, match=f"^{flag} has no effect under reward '(seed|matlab)'"):
      _configs(train_cli, argv, has_gpu)
  # the default is the track reward: the flag acts
  assert _configs(train_cli, ["--track-sigma", "0.03"], has_gpu)[0].track_sigma == 0.03
  # values that are off are accepted, and a preset's track-only term goes with its reward
  env = _configs(train_cli, ["--reward", "seed", "--sway-weight", "0", "--track-sigma", "0.05"], has_gpu)[0]
  assert (env.reward, env.sway_weight, env.track_sigma, env.lateral_sigma) == ("seed", 0.0, 0.05, None)
  assert _configs(train_cli, ["--reward", "seed"], has_gpu)[0].sway_weight == 0.0
  env = _configs(train_cli, ["--reward", "track", "--lateral-sigma", "0.02", "--sway-weight", "-5"], has_gpu)[0]
  assert (env.lateral_sigma, env.sway_weight) == (0.02, -5.0)


@pytest.mark.parametrize("has_gpu", [True, False])
def test_precise_preset_is_fast_with_the_measured_track_recipe(train_cli, has_gpu):
  # the job-P recipe that met the seed's 8 / 5 mm on an H200 (README, "Results"): the track reward
  # with a 1-cm x / 2-cm y kernel, K5 = -5, the path error observed, no fault flags, trained on
  # past the gait to the cap (330 s on a GPU, 1500 s CPU-sized, as measured)
  env, td3, train = _configs(train_cli, ["--preset", "precise"], has_gpu)
  fenv, ftd3, ftrain = _configs(train_cli, ["--preset", "fast"], has_gpu)
  assert (env.reward, env.track_sigma, env.lateral_sigma, env.sway_weight) == ("track", 0.01, 0.02, -5.0)
  assert (env.observe_path, env.observe_fault) == (True, False)
  assert tuple(env.reward_weights) == (5.0, -20.0, -50.0, 25.0) and env.fall_penalty == -10.0
  assert env.fault == "FR_knee:free@0..12"
  assert td3 == ftd3  # the learner is fast's
  assert train.gait_consecutive == 1000 and train.stop_on == "gait"
  assert train.max_time_s == (330.0 if has_gpu else 1500.0)
  # fast's robots and updates on a GPU; CPU-sized, the 8 updates of 512 its COM figures were measured
  # with (fast moved to 16 of 256 after them)
  assert (train.num_envs, train.batch_size, train.updates_per_iter) == (
      (ftrain.num_envs, ftrain.batch_size, ftrain.updates_per_iter) if has_gpu else (32, 512, 8))
  # flags still win, and the fast preset is untouched by it
  env, _, train = _configs(train_cli, ["--preset", "precise", "--sway-weight", "0", "--max-time", "60"], has_gpu)
  assert env.sway_weight == 0.0 and train.max_time_s == 60.0
  # on a GPU precise is fast trained past the gait; CPU-sized, fast keeps the 5-cm x kernel
  assert (fenv.track_sigma, fenv.lateral_sigma, ftrain.gait_consecutive) == (
      (0.01, 0.02, 2) if has_gpu else (0.05, None, 2))
  if has_gpu:
    assert _configs(train_cli, ["--preset", "precise"], has_gpu)[0] == fenv


def test_eval_every_steps_flag_reaches_the_train_config(train_cli):
  _, _, train = _configs(train_cli, [], True)
  assert train.eval_every_steps == 0 and train.eval_every_s == 20.0  # the clock by default
  _, _, train = _configs(train_cli, ["--eval-every-steps", "524288"], True)
  assert train.eval_every_steps == 524288
  from mjx_quad.train import flags as train_flags
  assert "eval_every_steps" in train_flags.RESUMABLE  # a --resume may change when it evaluates


def test_split_iteration_flag_reaches_the_train_config(train_cli):
  assert _configs(train_cli, [], True)[2].split_iteration is False  # one jit unless asked
  assert _configs(train_cli, ["--split-iteration", "1"], True)[2].split_iteration is True
  from mjx_quad.train import flags as train_flags
  assert "split_iteration" in train_flags.RESUMABLE  # a --resume may change how it compiles
