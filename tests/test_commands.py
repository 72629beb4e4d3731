"""Velocity commands (EnvConfig.commands, mjx_quad/sim/commands.py) and the `command` reward, against
hand-derived numbers: the draws' shares and ranges, a schedule's segments, the reward of a robot
whose velocities are set by hand, and the MJX env's command term, redraws and tracking pay."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.config import CommandConfig, EnvConfig
from mjx_quad.sim import commands, observation, rewards
from mjx_quad.sim.env import QuadrupedEnv, quat_to_rpy


@pytest.mark.parametrize("kw, match", [
    (dict(vx=(0.5, -0.3)), "vx range is inverted"),
    (dict(zero_share=1.5), "zero_share must be in"),
    (dict(resample_s=(0.0, 1.0)), "resample_s must be > 0"),
    (dict(schedule=((1.0, 0.2, 0.0, 0.0),)), "must start at t 0"),
    (dict(schedule=((0.0, 0.2, 0.0, 0.0), (0.0, 0.1, 0.0, 0.0))), "ascend"),
    (dict(schedule=((0.0, 0.2, 0.0),)), "4 finite numbers"),
    (dict(yaw_rate=(float("nan"), 1.0)), "yaw_rate must be finite"),
])
def test_command_config_refuses_bad_ranges(kw, match):
  with pytest.raises(ValueError, match=match):
    CommandConfig(**kw)


def test_command_reward_and_commands_need_each_other():
  with pytest.raises(ValueError, match="reward 'command' tracks velocity commands"):
    EnvConfig(reward="command")
  with pytest.raises(ValueError, match="commands are tracked by reward 'command' only"):
    EnvConfig(commands=CommandConfig())
  cfg = EnvConfig(reward="command", commands=CommandConfig())
  names = [t[0] for t in observation.layout(cfg)]
  assert names[-1] == "command" and dict((t[0], t[1]) for t in observation.layout(cfg))["command"] == 3


def test_draws_follow_the_ranges_and_the_zero_share():
  cfg = CommandConfig(vx=(-0.3, 0.5), vy=(-0.2, 0.2), yaw_rate=(-0.6, 0.6), zero_share=0.2)
  c = np.asarray(jax.vmap(lambda k: commands.sample(cfg, k))(jax.random.split(jax.random.PRNGKey(0), 4000)))
  zero = np.all(c == 0.0, axis=1)
  assert abs(zero.mean() - 0.2) < 0.03
  moving = c[~zero]
  for i, (lo, hi) in enumerate((cfg.vx, cfg.vy, cfg.yaw_rate)):
    assert moving[:, i].min() >= lo and moving[:, i].max() <= hi
    assert abs(moving[:, i].mean() - (lo + hi) / 2) < 0.03 * (hi - lo)  # uniform: the middle
  # a redraw only once its time has come, the next one 2-5 s later
  key, cmd = jax.random.PRNGKey(1), jnp.array([0.1, 0.0, 0.2])
  kept, due = commands.update(CommandConfig(), key, cmd, jnp.float32(3.0), jnp.float32(2.9))
  assert np.asarray(kept).tolist() == np.asarray(cmd).tolist() and float(due) == 3.0
  new, due = commands.update(CommandConfig(zero_share=0.0), key, cmd, jnp.float32(3.0), jnp.float32(3.0))
  assert not np.allclose(new, cmd) and 5.0 <= float(due) <= 8.0


def test_a_schedule_holds_each_segment_until_the_next():
  cfg = CommandConfig(schedule=((0.0, 0.2, 0.0, 0.0), (4.0, 0.0, 0.0, 0.5), (8.0, -0.1, 0.1, 0.0)))
  for t, want in ((0.0, [0.2, 0, 0]), (3.9, [0.2, 0, 0]), (3.99998, [0, 0, 0.5]), (4.0, [0, 0, 0.5]),
                  (7.5, [0, 0, 0.5]), (8.0, [-0.1, 0.1, 0]), (30.0, [-0.1, 0.1, 0])):
    np.testing.assert_allclose(commands.scheduled(cfg, jnp.float32(t)), want, atol=1e-7, err_msg=f"t {t}")
  cmd, due = commands.at_reset(cfg, jax.random.PRNGKey(0))
  np.testing.assert_allclose(cmd, [0.2, 0, 0], atol=1e-7)
  assert np.isinf(float(due))


def test_command_reward_by_hand():
  """v_fwd 0.3, v_side 0, w_z 0.3 under the command (0.2, 0.1, 0.5): lin error^2 0.01 + 0.01, yaw 0.04;
  v_z 0.1, w_x^2 + w_y^2 = 0.2, roll 0.1, pitch 0.2, z 0.25 (z_nom 0.26), K3 -50, K4 25, Ts/Tf 0.0025;
  the default widths 0.02 / 0.06, and widths of 0.25 set in the CommandConfig."""
  x = rewards.RewardInputs(v_x=0.3, y=0.0, z=0.25, pitch=0.2, prev_action=jnp.zeros(12), v_fwd=0.3, v_side=0.0,
                           w_z=0.3, cmd=jnp.array([0.2, 0.1, 0.5]), v_z=0.1, roll=0.1, w_xy=0.2)
  rest = -2 * 0.01 - 0.05 * 0.2 - 5 * (0.01 + 0.04) - 50 * 0.0001 + 25 * 0.0025
  for cc, s_v, s_w in ((CommandConfig(), 0.02, 0.06), (CommandConfig(lin_sigma=0.25, yaw_sigma=0.25), 0.25, 0.25)):
    r, terms = rewards.compute(x, EnvConfig(reward="command", commands=cc, nominal_height=0.26))
    assert float(r) == pytest.approx(np.exp(-0.02 / s_v) + 0.5 * np.exp(-0.04 / s_w) + rest, abs=1e-5)
    assert float(terms["r_cv"]) == pytest.approx(np.exp(-0.02 / s_v), abs=1e-6)
  with pytest.raises(ValueError, match="lin_sigma"):
    CommandConfig(lin_sigma=0.0)
  with pytest.raises(ValueError, match="yaw_sigma"):
    CommandConfig(yaw_sigma=float("nan"))


def _command_terms(cmds, cc, moving):
  """Mean r_cv + 0.5 r_cw over the commands `cmds` of a robot whose heading-frame velocity is
  moving(c) = (v_fwd, v_side, w_z), upright and level."""
  cfg = EnvConfig(reward="command", commands=cc)
  def one(c):
    v_fwd, v_side, w_z = moving(c)
    x = rewards.RewardInputs(v_x=v_fwd, y=0.0, z=0.26, pitch=0.0, prev_action=jnp.zeros(12), v_fwd=v_fwd,
                             v_side=v_side, w_z=w_z, cmd=c, v_z=0.0, roll=0.0, w_xy=0.0)
    terms = rewards.compute(x, cfg)[1]
    return terms["r_cv"] + 0.5 * terms["r_cw"]
  return float(jnp.mean(jax.vmap(one)(jnp.asarray(cmds, jnp.float32))))


def test_standing_still_earns_far_less_than_tracking_the_commands():
  """Under the default ranges (numpy draws: uniform, 10 % zero), a robot that stands still earns at
  most 40 % of perfect tracking's command terms (1.5 a step), and tracking at the issue's RMS targets
  (0.05 m/s off on vx and on vy, 0.1 rad/s) at least 75 %. Playground's width 0.25 paid standing 76 %:
  the policies trained on it (run 11) stood still for 20 M steps."""
  cc = CommandConfig()
  rng = np.random.default_rng(0)
  n = 4000
  zero = rng.random(n) < cc.zero_share
  cmds = np.where(zero[:, None], 0.0, rng.uniform(cc.lows, cc.highs, (n, 3)))
  stand = lambda c: (0.0 * c[0], 0.0 * c[1], 0.0 * c[2])
  near = lambda c: (c[0] + 0.05, c[1] + 0.05, c[2] + 0.1)
  assert _command_terms(cmds, cc, stand) / 1.5 <= 0.40
  assert _command_terms(cmds, cc, near) / 1.5 >= 0.75
  assert _command_terms(cmds, CommandConfig(lin_sigma=0.25, yaw_sigma=0.25), stand) / 1.5 >= 0.70


@pytest.fixture(scope="module")
def command_run():
  """The MJX env with commands redrawn every 0.1-0.2 s: 24 steps under small random actions."""
  cfg = EnvConfig(obs="onboard", reward="command", commands=CommandConfig(resample_s=(0.1, 0.2), zero_share=0.0),
                  fault="none", history=0)
  env = QuadrupedEnv(cfg)
  reset, step = jax.jit(env.reset), jax.jit(env.step)
  s = reset(jax.random.PRNGKey(3))
  rng = np.random.default_rng(0)
  states = [s]
  for _ in range(24):
    s = step(s, jnp.asarray(rng.uniform(-0.2, 0.2, 12), jnp.float32))
    states.append(s)
  return env, states


def test_env_observes_its_command_and_is_paid_for_the_one_it_acted_on(command_run):
  env, states = command_run
  cmds = np.stack([np.asarray(s.info["command"]) for s in states])
  np.testing.assert_allclose(np.stack([np.asarray(s.obs[-3:]) for s in states]), cmds, atol=0)
  changes = int(np.sum(np.any(np.diff(cmds, axis=0) != 0, axis=1)))
  assert 24 * 0.025 / 0.2 - 1 <= changes <= 24 * 0.025 / 0.1 + 1  # a redraw every 0.1-0.2 s
  lo, hi = np.asarray(env.config.commands.lows), np.asarray(env.config.commands.highs)
  assert np.all(cmds >= lo) and np.all(cmds <= hi)
  for k in range(1, len(states)):
    d, c = states[k].pipeline_state, cmds[k - 1]  # step k was acted on under the command observed before it
    yaw = float(quat_to_rpy(d.qpos[3:7])[2])
    vx, vy = float(d.qvel[0]), float(d.qvel[1])
    v_fwd, v_side = np.cos(yaw) * vx + np.sin(yaw) * vy, np.cos(yaw) * vy - np.sin(yaw) * vx
    want_cv = np.exp(-((v_fwd - c[0]) ** 2 + (v_side - c[1]) ** 2) / 0.02)  # the default widths
    want_cw = np.exp(-(float(d.qvel[5]) - c[2]) ** 2 / 0.06)
    assert float(states[k].metrics["r_cv"]) == pytest.approx(want_cv, abs=1e-5), k
    assert float(states[k].metrics["r_cw"]) == pytest.approx(want_cw, abs=1e-5), k


def test_evals_walk_a_command_policy_straight_ahead(command_run):
  """The gait eval and the seed scenarios score a command policy on the one command (target_speed, 0,
  0); a named schedule stays; a policy without commands is left alone."""
  env, _ = command_run
  forward = commands.straight_ahead(env.config)
  assert forward.commands.schedule == ((0.0, env.config.target_speed, 0.0, 0.0),)
  sched = dataclasses.replace(env.config, commands=CommandConfig(schedule=((0.0, 0.0, 0.1, 0.0),)))
  assert commands.straight_ahead(sched) is sched
  plain = EnvConfig()
  assert commands.straight_ahead(plain) is plain
  from mjx_quad.evaluate import gait
  ge = gait.GaitEval(env, ["none"], 1, steps=2)
  assert ge.env.config.commands.schedule == forward.commands.schedule


def test_the_controller_follows_the_command_and_clips_it_to_the_trained_ranges(command_run, tmp_path):
  """The Controller on the env's states builds its command term; a command outside the trained ranges
  (vx 0.5 m/s at most) is clipped with a warning naming it; a missing command is refused."""
  import os
  import sys
  sys.path.insert(0, os.path.dirname(__file__))
  from eval_fixtures import random_controller
  from mjx_quad.deploy.controller import ControllerError
  env, states = command_run
  c = random_controller(env, str(tmp_path / "joystick"), np.random.default_rng(4), 8)
  qadr, dadr = env.robot.qpos_adr, env.robot.dof_adr
  for s in states[:4]:
    qpos, qvel = np.asarray(s.pipeline_state.qpos, np.float64), np.asarray(s.pipeline_state.qvel, np.float64)
    c.step(quat=qpos[3:7], gyro=qvel[3:6], joint_pos=qpos[qadr], joint_vel=qvel[dadr],
           command=np.asarray(s.info["command"], np.float64))
    want = np.asarray(s.obs, np.float64)
    for name, sl in c.terms.items():  # all but the previous action (the env's was scripted)
      if name != "prev_action":
        np.testing.assert_allclose(c.obs[sl], want[sl], atol=1e-5, err_msg=name)
  x = dict(quat=[1.0, 0.0, 0.0, 0.0], gyro=np.zeros(3), joint_pos=env.robot.home_joints, joint_vel=np.zeros(12))
  with pytest.warns(UserWarning, match=r"command vx 0.9 is outside the trained range \[-0.3, 0.5\]: clipped to 0.5"):
    c.step(**x, command=[0.9, 0.0, 0.1])
  np.testing.assert_allclose(c.term("command"), [0.5, 0.0, 0.1], atol=1e-12)
  with pytest.raises(ControllerError, match="follows velocity commands: pass command"):
    c.step(**x)
  with pytest.raises(ControllerError, match="command is not finite at 2"):
    c.step(**x, command=[0.1, 0.0, float("nan")])


# ----- eval.py --commands: the schedule, its scores, the CLI ----------------------------------
def test_schedules_parse_clip_and_refuse_by_name():
  from mjx_quad.evaluate import command_eval
  from mjx_quad.evaluate.scenarios import EvalError
  trained = CommandConfig()
  sched, notes = command_eval.parse_schedule("standard", trained)
  assert [s[0] for s in sched] == [0, 4, 8, 12, 16, 20] and sched[2][1:] == (0.0, 0.0, 0.5) and not notes
  sched, notes = command_eval.parse_schedule("0.9,0,0@0; 0,-0.5,0.1@2", trained)
  assert sched == ((0.0, 0.5, 0.0, 0.0), (2.0, 0.0, -0.2, 0.1))
  assert notes == ["--commands segment 1 '0.9,0,0@0': vx 0.9 is outside the trained range [-0.3, 0.5]: clipped to 0.5",
                   "--commands segment 2 '0,-0.5,0.1@2': vy -0.5 is outside the trained range [-0.2, 0.2]: clipped to -0.2"]
  for bad, match in (("0.2,0@0", "needs 3 finite numbers"), ("0.2,0,0@1", "first segment starts at 0"),
                     ("0.2,0,0@0; 0,0,0@0", "starts ascend"), ("fast", "is not 'vx,vy,yaw@t'"), (" ; ", "no segment")):
    with pytest.raises(EvalError, match=match):
      command_eval.parse_schedule(bad, trained)
  with pytest.raises(EvalError, match="needs a policy trained with velocity commands"):
    command_eval.parse_schedule("standard", None)


def test_tracking_scores_each_segment_by_hand():
  """Two robots, yawed by 90 deg, 2 s: command (0.3, 0, 0) then (0, 0, 0.5) from 1 s; robot 0 moves along
  world +y at 0.25 m/s (heading-frame forward 0.25: error 0.05) turning at 0.4 rad/s in the second
  segment (error 0.1); robot 1 falls at 1.5 s: its second segment is not scored."""
  from mjx_quad.evaluate import command_eval
  dt, T = 0.025, 81
  t = np.arange(T) * dt
  qpos = np.zeros((2, T, 7)); qvel = np.zeros((2, T, 6))
  qpos[..., 3:7] = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]
  qvel[:, t < 1.0, 1] = 0.25
  qvel[:, t >= 1.0, 5] = 0.4
  valid = np.ones((2, T), bool)
  valid[1, t > 1.5] = False
  traj = {"t": t, "qpos": qpos, "qvel": qvel, "valid": valid}
  sched = ((0.0, 0.3, 0.0, 0.0), (1.0, 0.0, 0.0, 0.5))
  rms = command_eval.tracking(traj, sched, 2.0, settle_s=0.25)
  np.testing.assert_allclose(rms[0], [[0.05, 0.0, 0.0], [0.0, 0.0, 0.1]], atol=1e-9)
  np.testing.assert_allclose(rms[1, 0], [0.05, 0.0, 0.0], atol=1e-9)
  assert np.isnan(rms[1, 1]).all()


def test_path_deviation_by_hand():
  """Command (0.2, 0, 0) for 1 s, then (0.2, 0, 0.5) (an arc of radius 0.4 m) to 2 s; settle 0.25 s.
  Robot 0 heads world +y: in the first segment it walks 0.21 m/s along (+0.01 m/s: 7.25 mm after the
  scored 0.725 s) and drifts 4 mm/s to its left (world -x: 2.9 mm); in the second it walks the arc
  exactly (integrated in 1 ms steps, not by the closed form): 0. Robot 1 falls at 1.5 s: its second
  segment is NaN."""
  from mjx_quad.evaluate import command_eval
  dt, T = 0.025, 81
  t = np.arange(T) * dt
  com = np.zeros((2, T, 3))
  yaw = np.full(T, np.pi / 2)
  first = t < 1.0 + 1e-9
  com[:, first, 1] = 0.21 * t[first]
  com[:, first, 0] = -0.004 * np.clip(t[first] - 0.25, 0.0, None)
  p, psi, k = com[0, 40, :2].copy(), np.pi / 2, 40  # t = 1.0: the arc from the second segment's start
  for i in range(1, 1001):  # 1 ms Euler steps of the commanded heading and velocity
    p += 1e-3 * 0.2 * np.array([np.cos(psi), np.sin(psi)])
    psi += 1e-3 * 0.5
    if i % 25 == 0:
      k += 1
      com[:, k, :2], yaw[k] = p, psi
  qpos = np.zeros((2, T, 7))
  qpos[..., 3], qpos[..., 6] = np.cos(yaw / 2), np.sin(yaw / 2)
  valid = np.ones((2, T), bool)
  valid[1, t > 1.5] = False
  traj = {"t": t, "qpos": qpos, "com": com, "valid": valid}
  sched = ((0.0, 0.2, 0.0, 0.0), (1.0, 0.2, 0.0, 0.5))
  dev = command_eval.path_deviation(traj, sched, 2.0, settle_s=0.25)
  np.testing.assert_allclose(dev[0, 0], [0.01 * 0.725, 0.004 * 0.725], atol=1e-9)
  np.testing.assert_allclose(dev[0, 1], [0.0, 0.0], atol=2e-4)  # Euler's error over 0.75 s of arc
  np.testing.assert_allclose(dev[1, 0], dev[0, 0], atol=1e-12)
  assert np.isnan(dev[1, 1]).all()


def test_eval_cli_plays_a_schedule_natively(tmp_path):
  import json
  import os
  import sys
  sys.path.insert(0, os.path.dirname(__file__))
  from eval_fixtures import load_eval_cli, make_fixture_policy
  from mjx_quad.train import presets
  cfg = EnvConfig(**dict({k: v for k, v in presets.JOYSTICK["env"].items() if k != "dr"}, critic_obs="same"))
  pol = make_fixture_policy(str(tmp_path / "joy"), env_config=cfg)
  cli = load_eval_cli("eval_cli_commands")
  out = str(tmp_path / "out")
  rc = cli.main(["--policy", pol, "--commands", "0.2,0,0@0; 0,0,0.9@0.5", "--fault", "FR_knee:free",
                 "--onset", "0.3", "--duration", "1", "--episodes", "2", "--out", out, "--quiet"])
  assert rc == 0
  m = json.load(open(os.path.join(out, "commands.json")))
  assert list(m["cases"]) == ["none", "FR_knee:free", "FR_knee:free@0.3"] and m["backend"] == "mujoco"
  assert m["schedule"] == [[0.0, 0.2, 0.0, 0.0], [0.5, 0.0, 0.0, 0.6]]  # the yaw rate clipped to 0.6
  assert os.path.getsize(os.path.join(out, "commands.png")) > 10_000
  seg = m["cases"]["FR_knee:free"]["segments"][0]
  assert seg["max_dx_mm"] is None or seg["max_dx_mm"] >= 0.0  # the robots that finished it (or none)
  assert cli.main(["--policy", pol, "--commands", "0.2,0,0@1", "--out", str(tmp_path / "bad"), "--quiet"]) == 2
  assert cli.main(["--policy", pol, "--commands", "standard", "--scenario", "seed-sim", "--out",
                   str(tmp_path / "bad2"), "--quiet"]) == 2
  # the matrix under the schedule: its robots play it, natively, to its last start + 4 s by default
  out = str(tmp_path / "matrix")
  assert cli.main(["--policy", pol, "--commands", "0.2,0,0@0; 0,0.1,0@0.5", "--matrix", "--backend", "mujoco",
                   "--episodes", "1", "--onset", "0.2", "--out", out, "--quiet"]) == 0
  mm = json.load(open(os.path.join(out, "matrix.json")))
  assert mm["command_schedule"] == [[0.0, 0.2, 0.0, 0.0], [0.5, 0.0, 0.1, 0.0]] and mm["duration_s"] == pytest.approx(4.5)
  straight = str(tmp_path / "straight")  # without the schedule: the straight walk, the same 4.5 s and starts
  assert cli.main(["--policy", pol, "--matrix", "--backend", "mujoco", "--episodes", "1", "--onset", "0.2",
                   "--duration", "4.5", "--out", straight, "--quiet"]) == 0
  ms = json.load(open(os.path.join(straight, "matrix.json")))
  assert "command_schedule" not in ms
  assert ms["healthy"]["mean_lateral_drift_mm"] != pytest.approx(mm["healthy"]["mean_lateral_drift_mm"], rel=1e-6)


def test_suites_under_a_schedule_play_it_on_both_backends(tmp_path):
  """command_eval.with_schedule: MJX's eval env and the native robot both take the schedule (not the
  straight walk at target_speed that a command policy otherwise plays)."""
  import os
  import sys
  sys.path.insert(0, os.path.dirname(__file__))
  from eval_fixtures import make_fixture_policy
  from mjx_quad.evaluate import command_eval
  from mjx_quad.evaluate.native_robot import NativeRobot
  from mjx_quad.evaluate.rollout_mjx import eval_env_config, load
  from mjx_quad.train import presets
  cfg = EnvConfig(**dict({k: v for k, v in presets.JOYSTICK["env"].items() if k != "dr"}, critic_obs="same"))
  lp = load(make_fixture_policy(str(tmp_path / "joy"), env_config=cfg))
  sched = ((0.0, 0.1, 0.0, 0.0), (2.0, 0.0, 0.0, -0.3))
  assert NativeRobot(lp).schedule == ((0.0, cfg.target_speed, 0.0, 0.0),)
  played = command_eval.with_schedule(lp, sched)
  assert NativeRobot(played).schedule == sched
  assert eval_env_config(played).commands.schedule == sched
