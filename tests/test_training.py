"""The jitted training iteration, train.py end to end, resume, checkpoints and export."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.train import checkpoint, state as train_state, trainer as training
from mjx_quad.deploy import export
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = dict(num_envs=4, env_steps_per_iter=2, updates_per_iter=2, batch_size=16, buffer_size=64,
            warmup_steps=8)


@pytest.fixture(scope="session")
def tiny_trainer():
  return training.Trainer(EnvConfig(fault="FR_knee:free@0.1", episode_steps=6), TD3Config(),
                          TrainConfig(**TINY))


@pytest.fixture(scope="session")
def trained_state(tiny_trainer):
  """A state after 12 iterations (buffer wrapped: 12 * 8 rows > 64), and the metrics seen."""
  ts = tiny_trainer.init(jax.random.PRNGKey(0))
  history = []
  for _ in range(12):
    ts, m = tiny_trainer.iteration(ts)
    history.append(jax.device_get(m))
  return ts, history


@pytest.mark.slow
def test_iteration_compiles_once_and_counts(tiny_trainer, trained_state):
  ts, history = trained_state
  assert tiny_trainer.num_traces == 1, "the iteration was traced more than once (recompile)"
  assert int(ts.iteration) == 12
  assert ts.buffer.size.shape == (1,)  # one shard on one device
  assert int(ts.buffer.size[0]) == 64  # 96 rows inserted into 64
  assert int(ts.buffer.insert_pos[0]) == 96 % 64
  # 6-step episodes: each robot has finished at least one episode by 24 steps (by fall or time limit)
  assert int(ts.episodes) >= 4
  assert int(ts.recent_count) == min(int(ts.episodes), training.RECENT)
  # updates start once the buffer holds a batch (16 rows = 2 iterations) and the critic moves
  assert history[0]["td3/critic_loss"] == 0.0
  assert history[-1]["td3/critic_loss"] > 0.0
  assert int(ts.agent.num_updates) == 2 * 11
  for m in history:
    for k, v in m.items():
      assert np.all(np.isfinite(v)) or k == "recent_return", k


def test_initial_policy_is_the_policy_init_holds(tiny_trainer):
  """Trainer.initial_policy(key) (what the peers' step-0 eval judges while init compiles) equals the
  obs stats and policy params of init(key)'s state, leaf for leaf; another key gives another policy."""
  from mjx_quad.agent import td3
  key = jax.random.PRNGKey(3)
  ts = tiny_trainer.init(key)
  want = (ts.obs_stats, td3.policy_params(ts.agent))
  got = tiny_trainer.initial_policy(key)
  assert jax.tree.structure(got) == jax.tree.structure(want)
  for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  other = tiny_trainer.initial_policy(jax.random.PRNGKey(4))[1]
  assert any(not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(other), jax.tree.leaves(want[1])))


def test_push_recent_keeps_last_finished_returns():
  ring = jnp.zeros(training.RECENT)
  vals = jnp.arange(8.0)
  mask = jnp.array([1, 0, 1, 0, 0, 1, 1, 0], bool)
  ring, pos, count = train_state.push_recent(ring, jnp.int32(training.RECENT - 2), jnp.int32(0), vals, mask)
  # four returns 0, 2, 5, 6 written at positions 98, 99, 0, 1
  assert int(pos) == 2 and int(count) == 4
  np.testing.assert_array_equal(np.asarray(ring)[[98, 99, 0, 1]], [0, 2, 5, 6])
  # more finished than the window holds: only the last RECENT survive
  many = jnp.arange(250.0)
  ring2, pos2, count2 = train_state.push_recent(jnp.zeros(training.RECENT), jnp.int32(0), jnp.int32(0),
                                              many, jnp.ones(250, bool))
  assert int(count2) == training.RECENT and int(pos2) == 0
  np.testing.assert_array_equal(np.sort(np.asarray(ring2)), np.arange(150.0, 250.0))


@pytest.mark.slow
def test_transitions_bootstrap_through_truncation_only(tiny_trainer, trained_state):
  """Rows that ended by time limit have truncated=1, terminated=0 and next_obs = the true final obs."""
  ts, _ = trained_state
  b = jax.tree.map(lambda x: x[0], jax.device_get(ts.buffer.data))
  size = int(ts.buffer.size[0])
  term, trunc = b.terminated[:size], b.truncated[:size]
  assert set(np.unique(term)) <= {0.0, 1.0} and set(np.unique(trunc)) <= {0.0, 1.0}
  assert not np.any((term > 0) & (trunc > 0))
  assert np.any(trunc > 0), "6-step episodes must produce time-limit truncations"
  # the stored next_obs of a truncated row is a mid-air-free final state, not the reset pose:
  # a reset starts at t=0 with prev_action = 0; the final obs carries the last action taken.
  layout = tiny_trainer.base_env.obs_layout()
  off = sum(s for n, s, *_ in layout[:layout.index(next(l for l in layout if l[0] == "prev_action"))])
  rows = np.nonzero(trunc > 0)[0]
  np.testing.assert_allclose(b.next_obs[rows, off:off + 12], b.action[rows], atol=1e-6)


@pytest.mark.slow
def test_export_matches_actor_and_loads_without_jax(tmp_path, tiny_trainer, trained_state):
  ts, _ = trained_state
  path = str(tmp_path / "policy")
  export.save_policy(path, jax.device_get(ts.agent.actor_params), env=tiny_trainer.base_env,
                     obs_stats=jax.device_get(ts.obs_stats), train_config=tiny_trainer.train_config,
                     td3_config=tiny_trainer.td3_config)
  pol = export.load_policy(path)
  obs = np.asarray(jax.device_get(ts.env_state.obs))
  obs = np.concatenate([obs, obs + np.random.default_rng(0).normal(size=obs.shape).astype(np.float32)])
  want = np.asarray(tiny_trainer.policy(ts.agent.actor_params, ts.obs_stats, jnp.asarray(obs)))
  np.testing.assert_allclose(pol(obs), want, atol=1e-5)
  meta = json.load(open(os.path.join(path, "policy.json")))
  names = [t["name"] for t in meta["observation"]["terms"]]
  assert names[:3] == ["height", "lateral", "quat"] and meta["observation"]["size"] == obs.shape[1]
  assert meta["model"]["sha256"] == tiny_trainer.base_env.robot.model_sha256
  assert meta["action"]["torque_limit"] == 25.0 and meta["control_dt"] == 0.025
  code = (f"import sys, numpy as np; from mjx_quad.deploy.export import load_policy; "
          f"p = load_policy({path!r}); a = p(np.zeros((3, {obs.shape[1]}), np.float32)); "
          f"assert a.shape == (3, 12); assert 'jax' not in sys.modules, 'jax was imported'; print('ok')")
  r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                     env=dict(os.environ, PYTHONPATH=ROOT))
  assert r.returncode == 0 and "ok" in r.stdout, r.stderr


@pytest.mark.slow
def test_gait_eval_compiled_ahead_from_shapes_equals_the_jit(tiny_trainer, trained_state):
  # the runner compiles the gait eval in a thread from the state's shapes, taken before the first
  # iteration donates the state; the executable must give what the jitted eval gives
  ts, _ = trained_state
  state = jax.tree.map(jnp.array, ts)  # a copy: the iteration below donates it
  spec = tiny_trainer.evaluation_spec(state)
  state, _ = tiny_trainer.iteration(state)  # `spec` outlives the donated arrays
  from mjx_quad.agent import td3
  by_jit = jax.device_get(tiny_trainer.evaluate(td3.policy_params(state.agent), state.obs_stats,
                                                tiny_trainer.gait.inputs))
  tiny_trainer.compile_evaluation(spec)
  assert tiny_trainer._evaluate_compiled is not None
  ahead = jax.device_get(tiny_trainer.run_evaluation(state))
  assert set(ahead) == set(by_jit) and "success" in ahead
  for k in by_jit:
    np.testing.assert_array_equal(ahead[k], by_jit[k], err_msg=k)


def test_load_policy_rejects_bad_dirs(tmp_path):
  with pytest.raises(export.PolicyError, match="not found"):
    export.load_policy(str(tmp_path / "nope"))
  d = tmp_path / "bad"
  d.mkdir()
  (d / "policy.json").write_text("{not json")
  (d / "actor.npz").write_bytes(b"garbage")
  with pytest.raises(export.PolicyError, match="corrupt policy.json"):
    export.load_policy(str(d))
  (d / "policy.json").write_text(json.dumps({"format": export.FORMAT, "network": {"input_size": 3, "layers": []},
                                             "observation": {"size": 3}}))
  with pytest.raises(export.PolicyError, match="corrupt actor.npz"):
    export.load_policy(str(d))


def _train(*args, check=True):
  cmd = [sys.executable, os.path.join(ROOT, "train.py"), "--num-envs", "8", "--batch-size", "32",
         "--buffer-size", "512", "--warmup-steps", "16", "--env-steps-per-iter", "2",
         "--updates-per-iter", "2", "--episode-steps", "20", "--log-every", "0", "--checkpoint-every", "1e9",
         "--final-eval", "0", *args]
  r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=ROOT))
  if check:
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
  return r


def _strip(args, names):
  out, skip = [], False
  for a in args:
    if skip:
      skip = False
      continue
    if a in names:
      skip = True
      continue
    out.append(a)
  return out


@pytest.mark.slow
def test_train_cli_writes_metrics_checkpoint_policy_and_resumes(tmp_path):
  out = str(tmp_path / "run")
  r = _train("--total-steps", "64", "--out", out, "--final-eval", "1")
  # the run ends with the exported policy's verdict on seed-sim and seed-onset (train.py -> final_eval)
  fe = json.load(open(os.path.join(out, "final_eval.json")))
  assert sorted(fe) == ["seed-onset", "seed-sim"] and all(sorted(v) == ["faulty", "healthy"] for v in fe.values())
  assert f"look closer: python eval.py --policy {os.path.join(out, 'policy')}" in r.stdout
  assert "=> NOT a working gait yet" in r.stdout  # 64 env steps of training: no gait
  lines = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl"))]
  assert lines[-1]["env_steps"] == 64 and lines[-1]["iteration"] == 4
  for key in ("reward/r_v", "reward/r_yo", "reward/r_Fs", "reward/r_Km", "fall_rate", "env_steps_per_s"):
    assert key in lines[-1]
  assert checkpoint.latest_step(os.path.join(out, "checkpoints")) == 4
  assert os.path.isfile(os.path.join(out, "policy", "policy.json"))
  before = export.load_policy(os.path.join(out, "policy"))
  assert os.path.isdir(os.path.join(out, "tb"))

  # a second run into the same directory without --resume must refuse, not overwrite
  r = _train("--total-steps", "64", "--out", out, check=False)
  assert r.returncode == 2 and "--resume" in r.stderr

  # resume: the step counter continues and the params are the checkpoint's (then train on)
  r = subprocess.run([sys.executable, os.path.join(ROOT, "train.py"), "--resume", out, "--total-steps", "96",
                      "--log-every", "0", "--final-eval", "0"], cwd=ROOT, capture_output=True, text=True,
                     env=dict(os.environ, PYTHONPATH=ROOT))
  assert r.returncode == 0, r.stderr[-3000:]
  assert "resumed from" in r.stdout and "iteration 4" in r.stdout
  lines = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl"))]
  assert lines[-1]["env_steps"] == 96 and lines[-1]["iteration"] == 6
  assert checkpoint.latest_step(os.path.join(out, "checkpoints")) == 6
  after = export.load_policy(os.path.join(out, "policy"))
  # 2 more iterations x 2 updates, policy_delay 2: the actor moved, but only a little from the
  # resumed params (a fresh init would differ by O(1))
  d = max(np.max(np.abs(a[0] - b[0])) for a, b in zip(after.layers, before.layers))
  assert 0 < d < 0.05

  # a corrupt newest checkpoint: the resume says so in one line and goes on from the one before,
  # which it restores completely; the corrupt one is set aside intact (issue 53)
  ck = os.path.join(out, "checkpoints", "6")
  for dirpath, _, files in os.walk(ck):
    for f in files:
      if not f.endswith(".json") and "state" in dirpath:
        with open(os.path.join(dirpath, f), "wb") as fh:
          fh.write(b"\0corrupt")
  r = subprocess.run([sys.executable, os.path.join(ROOT, "train.py"), "--resume", out, "--total-steps", "128",
                      "--final-eval", "0"],  # the final eval: the first run's
                     cwd=ROOT, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=ROOT))
  assert r.returncode == 0, r.stderr[-2000:]
  skipped = [l for l in r.stderr.splitlines() if "skipped checkpoint" in l]
  assert len(skipped) == 1 and "checkpoints/6" in skipped[0], r.stderr[-2000:]
  assert "resumed from" in r.stdout and "checkpoints/4" in r.stdout, r.stdout[-2000:]
  assert os.path.isdir(os.path.join(out, "skipped_checkpoints", "6"))


def test_train_cli_rejects_bad_input():
  for args, needle in ((["--fault", "XX_knee:free"], "XX_knee"), (["--num-envs", "-3"], "-3"),
                       (["--fault", "FR_knee:broken"], "broken"), (["--reward", "fancy"], "fancy"),
                       (["--eval-every-steps", "-5"], "must be >= 0, got '-5'"),
                       (["--xla-options", "xla_gpu_autotune_level=0,autotune=1"], "'autotune=1'")):
    r = _train(*args, "--total-steps", "8", "--out", "/tmp/never", check=False)
    assert r.returncode == 2, (args, r.stderr[-500:])
    assert needle in r.stderr.strip().splitlines()[-1], (args, r.stderr[-500:])


def test_eval_every_steps_must_be_a_non_negative_integer():
  assert TrainConfig().eval_every_steps == 0  # by default the evals keep the clock
  with pytest.raises(ValueError, match="eval_every_steps .*-1"):
    TrainConfig(eval_every_steps=-1)
  with pytest.raises(ValueError, match="eval_every_steps .*2.5"):
    TrainConfig(eval_every_steps=2.5)


def test_eval_compile_ahead_takes_auto_on_off():
  assert TrainConfig().eval_compile_ahead == "auto"
  for ok in ("auto", "on", "off"):
    TrainConfig(eval_compile_ahead=ok)
  with pytest.raises(ValueError, match="eval_compile_ahead .*'sometimes'"):
    TrainConfig(eval_compile_ahead="sometimes")


def test_onnx_export_matches_numpy_policy(tmp_path):
  ort = pytest.importorskip("onnxruntime")
  from mjx_quad.agent import normalizer
  from mjx_quad.agent import td3
  from mjx_quad.sim.env import QuadrupedEnv
  env = QuadrupedEnv(EnvConfig())
  nets = td3.make_networks(12, TD3Config())
  st = td3.init(jax.random.PRNGKey(3), env.observation_size, 12, nets, TD3Config())
  rng = np.random.default_rng(0)
  stats = normalizer.update(normalizer.init(env.observation_size),
                            jnp.asarray(rng.normal(2.0, 3.0, (64, env.observation_size)), jnp.float32))
  path = str(tmp_path / "pol")
  export.save_policy(path, jax.device_get(st.actor_params), env=env, obs_stats=jax.device_get(stats))
  pol = export.load_policy(path)
  obs = rng.normal(2.0, 3.0, (7, env.observation_size)).astype(np.float32)
  sess = ort.InferenceSession(os.path.join(path, "actor.onnx"), providers=["CPUExecutionProvider"])
  got = sess.run(["action"], {"obs": obs})[0]
  np.testing.assert_allclose(got, pol(obs), atol=1e-5)
  want = np.asarray(nets.actor.apply(st.actor_params, normalizer.normalize(stats, jnp.asarray(obs))))
  np.testing.assert_allclose(got, want, atol=1e-5)
