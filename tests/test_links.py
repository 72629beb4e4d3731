"""The links between env, auto-reset, trainer, replay buffer, checkpoint and host loop.

One tiny Trainer (4 robots, one env step and two TD3 updates per iteration, 4-step episodes,
fault `FR_knee:free@0..12`, fall penalty -3, no fault flags in the observation) is compiled
once and driven for 12 iterations. Before the first iteration four robots are put into
known situations: a fall on the LAST step of an episode, a time-limit truncation, a fall
mid-episode and non-finite physics. Every buffer row is then checked against expectations
computed here by hand from the stored observations (fall predicate, seed reward, episode
clock), not against the code's own flags. The same compiled trainer serves the checkpoint
round trip and the host loop (`runner.run`, whose Trainer is replaced by this one so that
nothing compiles twice): stop rule, step budget, SIGINT / SIGTERM saves.
"""
from __future__ import annotations

import dataclasses
import json
import os
import signal

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.train import checkpoint, run_dir, runner, trainer as training
from mjx_quad.agent import hparams
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.config_json import configs_dict

N = 4            # robots
E = 4            # steps per episode
DT = 0.025
ITERS = 12
WARMUP = 8       # env steps summed over robots: iterations 0 and 1 are warm-up
PENALTY = -3.0
FR_KNEE = 2
UPSIDE_DOWN = np.array([0.0, 1.0, 0.0, 0.0])
# observe_fault=False: height 0, lateral 1, quat 2:6, lin_vel 6:9, ang_vel 9:12, joint_pos 12:24,
# joint_vel 24:36, prev_action 36:48
OBS_SIZE = 48

ENV_CFG = EnvConfig(fault="FR_knee:free@0..12", episode_steps=E, fall_penalty=PENALTY, observe_fault=False)
# sigma 0: after warm-up an action is exactly the deterministic actor's
TD3_CFG = TD3Config(exploration="gaussian", expl_sigma=0.0, actor_hidden=(32, 32), critic_hidden=(32, 32))
# the host loop stops on the return rule here, and never runs a gait eval (its own compile)
_stop = {"stop_on": "return", "eval_every_s": 1e9} if "stop_on" in {f.name for f in dataclasses.fields(TrainConfig)} else {}
TRAIN_CFG = TrainConfig(num_envs=N, env_steps_per_iter=1, updates_per_iter=2, batch_size=8, buffer_size=64,
                        warmup_steps=WARMUP, save_buffer=True, log_every_s=0.0, checkpoint_every_s=1e9,
                        **_stop)


def _np(x):
  return np.asarray(jax.device_get(x))


# ----------------------------------------------------------------------------- references by hand
def rpy(q):
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
  pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
  return roll, pitch


def fell_by_hand(obs):
  """The README's fall: torso below 0.15 m or roll/pitch past 60 degrees."""
  roll, pitch = rpy(obs[..., 2:6].astype(np.float64))
  lim = np.deg2rad(60.0)
  return (obs[..., 0] < 0.15) | (np.abs(roll) > lim) | (np.abs(pitch) > lim)


def seed_reward_by_hand(obs):
  """r = -(v_x - 0.2)^2 - 20 y^2 - 50 (z - 0.26)^2 + 25 Ts/Tf, from the observation."""
  z, y, vx = obs[..., 0].astype(np.float64), obs[..., 1].astype(np.float64), obs[..., 6].astype(np.float64)
  return -(vx - 0.2) ** 2 - 20 * y ** 2 - 50 * (z - 0.26) ** 2 + 25 * (1.0 / E)


def actor_by_hand(params, stats, obs):
  """clip((obs - mean) / sqrt(var + 1e-8), -10, 10) -> relu MLP -> tanh (networks.py's layout)."""
  p = params["params"]
  x = np.clip((obs.astype(np.float64) - stats.mean) / np.sqrt(stats.var.astype(np.float64) + 1e-8), -10, 10)
  names = sorted(p, key=lambda n: int(n.split("_")[-1]))
  for i, n in enumerate(names):
    x = x @ np.asarray(p[n]["kernel"], np.float64) + np.asarray(p[n]["bias"], np.float64)
    x = np.maximum(x, 0.0) if i < len(names) - 1 else np.tanh(x)
  return x


# ----------------------------------------------------------------------------- the driven trainer
@pytest.fixture(scope="session")
def link_trainer():
  return training.Trainer(ENV_CFG, TD3_CFG, TRAIN_CFG)


def _inject(ts):
  """robot 0: upside down one step before the time limit (a fall on the last step);
  robot 1: upright one step before the time limit; robot 2: upside down at t = 0; robot 3: NaN qvel."""
  d = ts.env_state.pipeline_state
  qpos = d.qpos.at[0, 3:7].set(jnp.asarray(UPSIDE_DOWN, d.qpos.dtype))
  qpos = qpos.at[2, 3:7].set(jnp.asarray(UPSIDE_DOWN, d.qpos.dtype))
  qvel = d.qvel.at[3].set(jnp.nan)
  time = d.time.at[0].set((E - 1) * DT).at[1].set((E - 1) * DT)
  return ts.replace(env_state=ts.env_state.replace(pipeline_state=d.replace(qpos=qpos, qvel=qvel, time=time)))


@pytest.fixture(scope="session")
def driven(link_trainer):
  """12 iterations from the injected start; per-iteration snapshots taken before each call."""
  tr = link_trainer
  ts = _inject(tr.init(jax.random.PRNGKey(0)))
  snaps = []
  for _ in range(ITERS):
    snaps.append({"obs": _np(ts.env_state.obs), "actor": jax.device_get(ts.agent.actor_params),
                  "stats": jax.device_get(ts.obs_stats),
                  "onset": _np(ts.env_state.info["fault"].onset_s)})
    ts, _ = tr.iteration(ts)  # ts is donated: everything above was copied to the host first
  snaps.append({"obs": _np(ts.env_state.obs), "onset": _np(ts.env_state.info["fault"].onset_s)})
  rows = jax.tree.map(lambda x: _np(x)[0], ts.buffer.data)  # shard 0
  assert int(_np(ts.buffer.size)[0]) == N * ITERS  # no wrap: row 4 i + b = robot b, iteration i
  rows = jax.tree.map(lambda x: x[:N * ITERS].reshape((ITERS, N) + x.shape[1:]), rows)
  return ts, snaps, rows


def _nonfinite_rows(rows):
  return np.all(rows.next_obs == 0.0, axis=-1)


def test_buffer_rows_terminated_truncated_by_hand(driven):
  ts, snaps, rows = driven
  assert rows.obs.shape == (ITERS, N, OBS_SIZE)
  for leaf in jax.tree.leaves(rows):
    assert np.isfinite(leaf).all(), "a NaN reached the replay buffer"
  term, trunc = rows.terminated, rows.truncated
  assert set(np.unique(term)) <= {0.0, 1.0} and set(np.unique(trunc)) <= {0.0, 1.0}
  # the injected first iteration: fall on the last step -> terminated, NOT truncated
  np.testing.assert_array_equal(term[0], [1, 0, 1, 1])
  np.testing.assert_array_equal(trunc[0], [0, 1, 0, 0])
  bad = _nonfinite_rows(rows)
  np.testing.assert_array_equal(bad[0], [False, False, False, True])
  assert bad.sum() == 1
  # every row: terminated = fell (from its own next_obs, by hand) or non-finite; truncated = the
  # episode clock (counted here) reached E steps without a fall
  fell = fell_by_hand(rows.next_obs) & ~bad
  np.testing.assert_array_equal(term, (fell | bad).astype(np.float32))
  elapsed = np.array([E - 1, E - 1, 0, 0])
  exp_trunc = np.zeros((ITERS, N), np.float32)
  for i in range(ITERS):
    elapsed = elapsed + 1
    exp_trunc[i] = (elapsed >= E) & ~(fell[i] | bad[i])
    elapsed = np.where((elapsed >= E) | fell[i] | bad[i], 0, elapsed)
  np.testing.assert_array_equal(trunc, exp_trunc)
  assert trunc[1:].sum() >= 4, "4-step episodes must truncate after the injected ones"
  # the counters agree with the rows
  assert int(ts.nonfinite) == 1
  assert int(ts.falls) == int(fell.sum()) >= 2
  assert int(ts.episodes) == int(((term + trunc) > 0).sum())


def test_next_obs_is_the_next_obs_unless_the_episode_ended(driven):
  _, snaps, rows = driven
  ended = (rows.terminated + rows.truncated) > 0
  for i in range(ITERS):
    np.testing.assert_array_equal(rows.obs[i], snaps[i]["obs"])  # the row's obs is the pre-step obs
    nxt = snaps[i + 1]["obs"]
    for b in range(N):
      if ended[i, b]:
        # a finished robot was reset: its next_obs is the true final obs, not the reset one
        assert not np.allclose(rows.next_obs[i, b], nxt[b]), (i, b)
      else:
        np.testing.assert_array_equal(rows.next_obs[i, b], nxt[b], err_msg=f"iteration {i} robot {b}")
  # a truncated row's next_obs carries the action taken (prev_action), a reset obs carries zeros
  tr = rows.truncated > 0
  np.testing.assert_allclose(rows.next_obs[tr][:, 36:48], rows.action[tr], atol=1e-6)


def test_rewards_are_the_seed_reward_plus_fall_penalty(driven):
  _, _, rows = driven
  bad = _nonfinite_rows(rows)
  fell = fell_by_hand(rows.next_obs) & ~bad
  exp = np.where(bad, 0.0, seed_reward_by_hand(rows.next_obs) + PENALTY * fell)
  np.testing.assert_allclose(rows.reward, exp, rtol=1e-5, atol=1e-5)
  assert fell.sum() >= 2  # the penalty was exercised (robots 0 and 2 of the first iteration)


def test_warmup_then_the_deterministic_policy(driven, link_trainer):
  _, snaps, rows = driven
  warm_iters = WARMUP // N
  assert warm_iters == 2
  for i in range(ITERS):
    want = actor_by_hand(snaps[i]["actor"], snaps[i]["stats"], rows.obs[i])
    gap = np.abs(rows.action[i] - want).max()
    if i < warm_iters:
      assert np.all(np.abs(rows.action[i]) <= 1.0)
      assert gap > 0.1, f"iteration {i} (warm-up) acted with the policy"
    else:
      assert gap < 1e-5, f"iteration {i}: action is not the policy's ({gap})"
  # the policy's actions are not the warm-up's uniform draws: the actor did move between iterations
  a0 = actor_by_hand(snaps[2]["actor"], snaps[2]["stats"], rows.obs[-1])
  a1 = actor_by_hand(snaps[-2]["actor"], snaps[-2]["stats"], rows.obs[-1])
  assert np.abs(a0 - a1).max() > 1e-6


def test_auto_reset_draws_a_fresh_fault(driven):
  _, snaps, rows = driven
  ended = (rows.terminated + rows.truncated) > 0
  changed = 0
  for i in range(ITERS):
    before, after = snaps[i]["onset"], snaps[i + 1]["onset"]
    for b in range(N):
      np.testing.assert_array_equal(np.delete(after[b], FR_KNEE), np.inf)  # only the knee fails
      if ended[i, b]:
        # onset uniform in [0, 12] s, redrawn at every reset
        assert before[b, FR_KNEE] != after[b, FR_KNEE], (i, b)
        assert 0.0 <= after[b, FR_KNEE] <= 12.0
        changed += 1
      else:
        assert before[b, FR_KNEE] == after[b, FR_KNEE], (i, b)
  assert changed >= 8


# ----------------------------------------------------------------------------- checkpoints
def _leaves(tree):
  return {jax.tree_util.keystr(p): np.asarray(jax.device_get(v))
          for p, v in jax.tree_util.tree_leaves_with_path(tree)}


def test_resume_restores_every_leaf_exactly(driven, link_trainer, tmp_path):
  tr = link_trainer
  ts, _, _ = driven
  saved = jax.device_get(tr.checkpoint_tree(ts))
  want = _leaves(saved)
  assert {"agent", "obs_stats", "rng", "counters", "buffer"} <= set(saved)
  checkpoint.save(str(tmp_path / "ck"), 12, saved, {"note": "test"})
  fresh = tr.init(jax.random.PRNGKey(1))
  before = _leaves(tr.checkpoint_tree(fresh))
  restored, meta, step = checkpoint.restore(str(tmp_path / "ck"), tr.checkpoint_tree(fresh))
  assert step == 12 and meta == {"note": "test"}
  got = _leaves(tr.checkpoint_tree(tr.from_checkpoint_tree(fresh, restored)))
  assert set(got) == set(want)
  for k in want:
    assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
    np.testing.assert_array_equal(got[k], want[k], err_msg=k)
  # the test bites: what a forgotten part would leave behind (the fresh init) differs from the
  # checkpoint in every group (optimiser moments, targets, stats, rng, counters, buffer)
  for g in ("obs_stats", "rng", "counters", "buffer"):
    ks = [k for k in want if k.startswith(f"['{g}']")]
    assert ks and any(not np.array_equal(before[k], want[k]) for k in ks), g
  for name in ("actor_params", "critic_params", "target_actor_params", "target_critic_params",
               "actor_opt_state", "critic_opt_state"):
    ks = [k for k in want if k.startswith(f"['agent'].{name}")]
    assert ks and any(not np.array_equal(before[k], want[k]) for k in ks), name
  # and the state itself (not only its checkpoint view) carries them
  res = tr.from_checkpoint_tree(fresh, restored)
  for a, b in ((res.agent, ts.agent), (res.obs_stats, ts.obs_stats), (res.rng, ts.rng), (res.buffer, ts.buffer)):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
      np.testing.assert_array_equal(_np(x), _np(y))


def test_resume_of_a_checkpoint_from_before_a_hyperparameter_was_added(driven, link_trainer, tmp_path):
  """A checkpoint written before `lateral_weight` existed (its hp record lacks the field) resumes
  through run_dir.restore: the saved fields come back, the new one keeps the run's value."""
  tr = link_trainer
  ts, _, _ = driven
  saved = jax.device_get(tr.checkpoint_tree(ts))
  old_hp = {k: np.float32(v) for k, v in hparams.as_dict(saved["hp"]).items() if k != "lateral_weight"}
  old_hp["tau"] = np.float32(0.123)  # differs from the run's tau: must come from the checkpoint
  saved["hp"] = old_hp
  configs = configs_dict(ENV_CFG, TD3_CFG, TRAIN_CFG)
  meta = {"configs": {k: configs[k] for k in ("env", "td3")}, "buffer_shards": tr.num_shards}
  checkpoint.save(str(tmp_path / "ck"), 7, saved, meta)
  fresh = tr.init(jax.random.PRNGKey(1))
  res, _ = run_dir.restore(tr, fresh, str(tmp_path / "ck"), configs, lambda *a: None)
  assert float(res.hp.tau) == pytest.approx(0.123)
  assert float(res.hp.lateral_weight) == float(fresh.hp.lateral_weight) == ENV_CFG.reward_weights[1]
  np.testing.assert_array_equal(_np(res.agent.actor_params["params"]["Dense_0"]["kernel"]),
                                _np(ts.agent.actor_params["params"]["Dense_0"]["kernel"]))


# ----------------------------------------------------------------------------- the host loop
class _Proxy:
  """The compiled link trainer, with a hook called after each iteration (i = iterations done)."""

  def __init__(self, trainer, hook=None):
    self._t, self._hook, self.calls = trainer, hook, 0

  def __getattr__(self, name):
    return getattr(self._t, name)

  def iteration(self, ts):
    out = self._t.iteration(ts)
    self.calls += 1
    if self._hook:
      self._hook(self.calls)
    return out


@pytest.fixture
def use_trainer(monkeypatch, link_trainer):
  def install(hook=None):
    proxy = _Proxy(link_trainer, hook)
    monkeypatch.setattr(runner.training, "Trainer", lambda *a, **k: proxy)
    return proxy
  return install


def _records(out):
  with open(os.path.join(out, "metrics.jsonl")) as f:
    return [json.loads(line) for line in f]


def test_stop_rule_waits_for_100_finished_episodes(tmp_path, use_trainer):
  use_trainer()
  out = str(tmp_path / "run")
  tc = dataclasses.replace(TRAIN_CFG, target_return=-1e9, total_steps=10**9)  # any return reaches it
  s = runner.run(ENV_CFG, TD3_CFG, tc, out, quiet=True, max_time_s=600)
  assert s["stop_reason"].startswith("target return"), s["stop_reason"]
  recs = _records(out)  # log_every_s = 0: one record per iteration
  assert recs[-1]["episodes"] >= training.RECENT > recs[-2]["episodes"]
  assert s["iterations"] == recs[-1]["iteration"] == len(recs)


def test_step_budget_stops_and_saves(tmp_path, use_trainer):
  use_trainer()
  out = str(tmp_path / "run")
  tc = dataclasses.replace(TRAIN_CFG, target_return=1e9, total_steps=5 * N)
  s = runner.run(ENV_CFG, TD3_CFG, tc, out, quiet=True, max_time_s=600)
  assert s["stop_reason"].startswith("step budget"), s["stop_reason"]
  assert s["iterations"] == 5 and _records(out)[-1]["env_steps"] == 5 * N
  assert checkpoint.latest_step(os.path.join(out, run_dir.CKPT_SUBDIR)) == 5


def test_evals_by_env_steps_land_where_the_iterations_cross_each_multiple(tmp_path, use_trainer):
  # N = 4 env steps per iteration, an eval every 6 env steps: the iterations ending at 8, 12, 20 and
  # 24 env steps are the first past 6, 12, 18 and 24 (28, the budget's end, crosses none); the clock
  # (eval_every_s 1e9) plays no part
  # ... and a run resumed after iteration 3 (12 env steps) counts from the checkpoint's env steps:
  # its evals come at 20 and 24, not at the 6th / 12th env step of its own session
  use_trainer()
  out = str(tmp_path / "run")
  tc = dataclasses.replace(TRAIN_CFG, total_steps=7 * N, stop_on="none", eval_every_s=1e9, eval_every_steps=6)
  s = runner.run(ENV_CFG, TD3_CFG, tc, out, quiet=True, max_time_s=600)
  assert s["iterations"] == 7
  assert [r["env_steps"] for r in _records(out) if r.get("eval")] == [8, 12, 20, 24]
  out2 = str(tmp_path / "resumed")
  s = runner.run(ENV_CFG, TD3_CFG, dataclasses.replace(tc, total_steps=3 * N), out2, quiet=True, max_time_s=600)
  assert s["iterations"] == 3
  n_first = len(_records(out2))
  s = runner.run(ENV_CFG, TD3_CFG, tc, out2, resume=True, quiet=True, max_time_s=600)
  assert s["iterations"] == 7
  assert [r["env_steps"] for r in _records(out2)[n_first:] if r.get("eval")] == [20, 24]


def test_time_bounded_run_compiles_the_gait_eval_ahead(tmp_path, use_trainer):
  # no step budget, a time cap: the runner compiles the gait eval in a thread beside the first
  # iteration, and the eval right after that iteration runs the executable it built
  proxy = use_trainer()
  proxy._t._evaluate_compiled = None
  out = str(tmp_path / "run")
  tc = dataclasses.replace(TRAIN_CFG, total_steps=0, max_episodes=0, stop_on="none", eval_every_s=1e-9,
                           eval_compile_ahead="on")
  s = runner.run(ENV_CFG, TD3_CFG, tc, out, quiet=True, max_time_s=1e-3)
  assert s["stop_reason"].startswith("max time"), s["stop_reason"]
  assert proxy._t._evaluate_compiled is not None, "the gait eval was not compiled ahead"
  evals = [r for r in _records(out) if r.get("eval")]
  assert len(evals) == 1 and s["iterations"] == 1
  assert 0.0 <= evals[0]["learners"][0]["min_success"] <= 1.0

  # 'auto' (the default) on this CPU backend: the same run compiles its eval lazily, and it still runs
  proxy._t._evaluate_compiled = None
  out2 = str(tmp_path / "run_auto")
  s = runner.run(ENV_CFG, TD3_CFG, dataclasses.replace(tc, eval_compile_ahead="auto"), out2, quiet=True,
                 max_time_s=1e-3)
  assert proxy._t._evaluate_compiled is None, "'auto' compiled the gait eval ahead on the CPU backend"
  evals = [r for r in _records(out2) if r.get("eval")]
  assert len(evals) == 1 and s["iterations"] == 1


def test_compile_beside_init_is_for_fresh_one_device_runs_off_the_cpu(monkeypatch):
  assert not runner.compiles_beside_init(False, False, 1)  # this CPU backend: compiled when first called
  monkeypatch.setattr(runner.jax, "default_backend", lambda: "gpu")
  assert runner.compiles_beside_init(False, False, 1)
  assert not any(runner.compiles_beside_init(*a) for a in ((True, False, 1), (False, True, 1), (False, False, 2)))


@pytest.mark.slow
def test_iteration_compiled_beside_init_trains_as_compiled_when_first_called(tmp_path, monkeypatch, use_trainer):
  """A GPU run compiles its iteration from the state's shapes in a thread beside init: init (run, not
  traced) is held until that compile has returned (60 s at most), which a compile begun after init
  would miss, and the run's states and records equal the lazily compiled run's."""
  import threading
  tc = dataclasses.replace(TRAIN_CFG, target_return=1e9, total_steps=4 * N)
  use_trainer()  # the lazy run: the shared link trainer (TRAIN_CFG), compiled when first called
  lazy = runner.run(ENV_CFG, TD3_CFG, tc, str(tmp_path / "lazy"), quiet=True, max_time_s=600)
  monkeypatch.undo()  # a fresh Trainer of the same configs for the early run
  compiled, init_waits, calls = threading.Event(), [], []
  real_compile, real_initial = jax.stages.Lowered.compile, training.Trainer.initial_state

  def signalling_compile(self, *a, **k):
    exe = real_compile(self, *a, **k)
    compiled.set()
    return exe

  def held_initial(self):
    calls.append(1)
    init_waits.append(compiled.wait(60.0))
    return real_initial(self)

  monkeypatch.setattr(runner, "compiles_beside_init", lambda *a: True)
  monkeypatch.setattr(jax.stages.Lowered, "compile", signalling_compile)
  monkeypatch.setattr(training.Trainer, "initial_state", held_initial)
  lines = []
  monkeypatch.setattr("builtins.print", lambda *a, **k: lines.append(" ".join(map(str, a))))
  early = runner.run(ENV_CFG, TD3_CFG, tc, str(tmp_path / "early"), quiet=False, max_time_s=600)
  assert init_waits == [True] and len(calls) == 1
  assert any("(its compile beside init)" in line for line in lines), lines
  assert early["iterations"] == lazy["iterations"] == 4 and early["stop_reason"] == lazy["stop_reason"]
  for x, y in zip(jax.tree.leaves(early["state"]), jax.tree.leaves(lazy["state"])):
    np.testing.assert_array_equal(_np(x), _np(y))
  drop = ("wall_s", "env_steps_per_s", "compile_s")  # times; the rest is what training computed
  assert ([{k: v for k, v in r.items() if k not in drop} for r in _records(str(tmp_path / "early"))]
          == [{k: v for k, v in r.items() if k not in drop} for r in _records(str(tmp_path / "lazy"))])


@pytest.mark.slow
def test_split_iteration_compiles_its_parts_side_by_side_and_trains_as_the_one_jit(tmp_path, monkeypatch,
                                                                                   use_trainer):
  """split_iteration (train.py --split-iteration 1): the iteration's two jits compile at once, in two
  threads (each compile waits, 60 s at most, until the other has begun, which one after the other
  would miss), beside init; the run's states and records equal the one-jit run's."""
  import threading
  tc = dataclasses.replace(TRAIN_CFG, target_return=1e9, total_steps=4 * N)
  use_trainer()  # the one-jit run: the shared link trainer (TRAIN_CFG), compiled when first called
  fused = runner.run(ENV_CFG, TD3_CFG, tc, str(tmp_path / "fused"), quiet=True, max_time_s=600)
  monkeypatch.undo()
  both_began, threads = threading.Barrier(2, timeout=60.0), []
  real_compile = jax.stages.Lowered.compile

  def meeting_compile(self, *a, **k):
    threads.append(threading.get_ident())
    if len(threads) <= 2:
      both_began.wait()  # raises BrokenBarrierError where the other compile does not begin meanwhile
    return real_compile(self, *a, **k)

  monkeypatch.setattr(runner, "compiles_beside_init", lambda *a: True)
  monkeypatch.setattr(jax.stages.Lowered, "compile", meeting_compile)
  split = runner.run(ENV_CFG, TD3_CFG, dataclasses.replace(tc, split_iteration=True), str(tmp_path / "split"),
                     quiet=True, max_time_s=600)
  assert len(threads) == 2 and threads[0] != threads[1], threads  # collect's and learn's, nothing after
  assert split["trainer"].num_traces == 1  # collect traced once: no recompile
  assert split["iterations"] == fused["iterations"] == 4 and split["stop_reason"] == fused["stop_reason"]
  for x, y in zip(jax.tree.leaves(split["state"]), jax.tree.leaves(fused["state"])):
    np.testing.assert_allclose(_np(x), _np(y), rtol=1e-6, atol=1e-7)
  drop = ("wall_s", "env_steps_per_s", "compile_s")
  strip = lambda rs: [{k: v for k, v in r.items() if k not in drop} for r in rs]
  got, want = strip(_records(str(tmp_path / "split"))), strip(_records(str(tmp_path / "fused")))
  assert [sorted(r) for r in got] == [sorted(r) for r in want]  # every metric, in each record
  for g, w in zip(got, want):
    for k, v in w.items():
      if isinstance(v, float):
        assert g[k] == pytest.approx(v, rel=1e-5, abs=1e-6, nan_ok=True), k
      else:
        assert g[k] == v, k


@pytest.mark.slow
def test_split_iteration_called_lazily_computes_the_one_jit_for_a_population():
  """Compiled when first called (the CPU, a resume), the split iteration of a population of two
  (each part vmapped over the members) gives the one jit's states and metrics."""
  members = [training.Member(0), training.Member(1, (("gamma", 0.9),))]
  tc = dataclasses.replace(TRAIN_CFG, warmup_steps=0)
  fused = training.Trainer(ENV_CFG, TD3_CFG, tc, members=members)
  split = training.Trainer(ENV_CFG, TD3_CFG, dataclasses.replace(tc, split_iteration=True), members=members)
  a, b = fused.initial_state(), split.initial_state()
  for _ in range(3):  # the third has a minibatch in the rings: updates run
    (a, ma), (b, mb) = fused.iteration(a), split.iteration(b)
    assert list(ma) == list(mb)
    for k in ma:
      np.testing.assert_allclose(np.asarray(mb[k]), np.asarray(ma[k]), rtol=1e-5, atol=1e-6, err_msg=k)
  assert float(np.max(np.abs(np.asarray(mb["td3/critic_loss"])))) > 0  # the updates ran
  for x, y in zip(jax.tree.leaves(b), jax.tree.leaves(a)):  # XLA fuses the two programs differently:
    np.testing.assert_allclose(_np(x), _np(y), rtol=1e-4, atol=1e-6)  # float rounding (seen: 2e-5)
  assert split.num_traces == 1


def test_split_iteration_is_for_one_device():
  with pytest.raises(ValueError, match="split_iteration runs on one device, not 2"):
    training.Trainer(ENV_CFG, TD3_CFG, dataclasses.replace(TRAIN_CFG, split_iteration=True), num_shards=2)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_saves_checkpoint_and_policy(tmp_path, use_trainer, sig):
  leaked = []
  guard = signal.signal(sig, lambda *_: leaked.append(sig))  # a signal the runner does not catch lands here
  try:
    use_trainer(hook=lambda i: os.kill(os.getpid(), sig) if i == 3 else None)
    out = str(tmp_path / "run")
    tc = dataclasses.replace(TRAIN_CFG, target_return=1e9, total_steps=8 * N)
    s = runner.run(ENV_CFG, TD3_CFG, tc, out, quiet=True, max_time_s=600)
  finally:
    signal.signal(sig, guard)
  assert not leaked, "the runner did not handle the signal"
  assert s["stop_reason"].startswith("interrupted") and sig.name in s["stop_reason"], s["stop_reason"]
  assert s["iterations"] == 3
  ck = os.path.join(out, run_dir.CKPT_SUBDIR)
  assert checkpoint.latest_step(ck) == 3
  assert os.path.isfile(os.path.join(out, run_dir.POLICY_SUBDIR, "actor.npz"))
  tr = s["trainer"]
  tree, meta, _ = checkpoint.restore(ck, tr.checkpoint_tree(s["state"]))
  assert meta["iteration"] == 3 and sig.name in meta["reason"]
  for x, y in zip(jax.tree.leaves(tree["agent"]), jax.tree.leaves(s["state"].agent)):
    np.testing.assert_array_equal(_np(x), _np(y))
