"""EnvConfig.impl = 'warp': the same env on MuJoCo Warp through MJX (runs where warp-lang installs).

The second opinion is MJX's JAX implementation: both must give the same physics for the same
starts, actions and faults (a contact-rich stance and a joint lock included).
"""
from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.sim import robot
from mjx_quad.config import EnvConfig
from mjx_quad.sim.env import QuadrupedEnv, check_impl


def test_impl_is_checked():
  with pytest.raises(ValueError, match="'cuda'"):
    EnvConfig(impl="cuda")


def test_warp_missing_gives_one_line_error(monkeypatch):
  monkeypatch.setitem(sys.modules, "warp", None)  # import warp -> ImportError
  with pytest.raises(ValueError, match="warp-lang") as e:
    check_impl("warp")
  assert "\n" not in str(e.value)
  assert check_impl("jax") == "jax"


def test_native_stderr_filter_drops_only_the_named_line(capfd):
  import os
  from mjx_quad.sim import quiet_import
  quiet_import._filter_fd2(lambda: os.write(2, b"Warp CUDA warning: Could not find or load the NVIDIA CUDA "
                                               b"driver. GPU ...\nsomething else\n"), quiet_import.WARP_NO_DRIVER)
  assert capfd.readouterr().err == "something else\n"
  with pytest.raises(RuntimeError):  # fd 2 is restored when fn raises
    quiet_import._filter_fd2(lambda: (_ for _ in ()).throw(RuntimeError("x")), "never")
  os.write(2, b"after\n")
  assert capfd.readouterr().err == "after\n"


def test_warp_start_prints_nothing():
  """A fresh process's `check_impl('warp')` (warp's init) writes nothing: no banner and, on a
  machine without an NVIDIA driver (this CPU), not warp's native "could not load the driver"."""
  import os
  import subprocess
  pytest.importorskip("warp")
  ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  r = subprocess.run([sys.executable, "-c", "from mjx_quad.sim.env import check_impl; check_impl('warp'); "
                      "import warp; print(warp.is_cuda_available())"], capture_output=True, text=True,
                     env=dict(os.environ, PYTHONPATH=ROOT), cwd=ROOT)
  assert r.returncode == 0, r.stderr
  assert r.stderr == "" and r.stdout.strip() in ("True", "False")


@pytest.mark.slow  # compiles the env twice, and warp's kernels (~30 s on 2 CPU cores, cold cache)
def test_warp_env_matches_jax_env(capfd):
  pytest.importorskip("warp")
  acts = 0.5 * np.random.default_rng(0).uniform(-1, 1, (8, 4, 12)).astype(np.float32)
  out = {}
  for impl in ("jax", "warp"):
    env = QuadrupedEnv(EnvConfig(fault="FR_knee:locked@0.1,RL_knee:free", impl=impl, warp_worlds=4))
    if impl == "warp":  # the solver caps are ours and stay quiet; buffer overflows still warn
      from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType as O
      w = int(env.mjx_model.opt._impl.warn_overflow)
      assert not w & (O.ITERATIONS | O.LS_ITERATIONS) and w & O.NARROWPHASE and w & O.NEFC
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 4))
    step = jax.jit(jax.vmap(env.step))
    q, obs = [], []
    for a in acts:
      s = step(s, jnp.asarray(a))
      q.append(np.asarray(s.pipeline_state.qpos))
      obs.append(np.asarray(s.obs))
    out[impl] = (np.stack(q), np.stack(obs), np.asarray(s.reward))
    free_act = int(env.robot.actuator_id[robot.joint_index("RL_knee")])
    assert np.all(np.asarray(s.pipeline_state.ctrl)[:, free_act] == 0.0)  # free-swinging: no torque
  (qj, oj, rj), (qw, ow, rw) = out["jax"], out["warp"]
  assert np.isfinite(qw).all() and np.abs(qw - qj).max() < 1e-5  # measured 2.5e-7 after 40 physics steps
  np.testing.assert_allclose(ow, oj, atol=1e-4)
  np.testing.assert_allclose(rw, rj, atol=1e-5)
  k = int(QuadrupedEnv(EnvConfig()).robot.qpos_adr[robot.joint_index("FR_knee")])
  assert np.ptp(qw[4:, :, k], axis=0).max() < 5e-3  # locked from 0.1 s: the knee holds (soft lock: 2e-3)
  out = capfd.readouterr().out
  assert "iteration" not in out and "Module" not in out  # no solver-cap or kernel-load chatter


@pytest.mark.slow
def test_warp_auto_reset_and_training_iteration():
  """AutoReset on warp (its buffers are not selected, the rest is) and one jitted TD3 iteration."""
  pytest.importorskip("warp")
  from mjx_quad.train import trainer as training
  from mjx_quad.config import TD3Config, TrainConfig
  from mjx_quad.sim.auto_reset import AutoReset
  env = AutoReset(QuadrupedEnv(EnvConfig(fault="FR_knee:free", impl="warp", episode_steps=3, warp_worlds=4)))
  s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 4))
  step = jax.jit(jax.vmap(env.step))
  times = []
  for _ in range(4):
    s = step(s, jnp.zeros((4, 12)))
    times.append(np.asarray(s.pipeline_state.time))
  np.testing.assert_allclose(np.stack(times)[:, 0], [0.025, 0.05, 0.0, 0.025], atol=1e-6)  # reset at step 3
  assert np.isfinite(np.asarray(s.obs)).all()
  with pytest.raises(ValueError, match="warp_worlds 4"):  # 2 gait cases x 4 starts = 8 robots > 4
    training.Trainer(EnvConfig(fault="FR_knee:free", impl="warp", warp_worlds=4), TD3Config(),
                     TrainConfig(num_envs=4, eval_episodes=4))
  tr = training.Trainer(EnvConfig(fault="FR_knee:free", impl="warp", episode_steps=6, warp_worlds=4),
                        TD3Config(actor_hidden=(16,), critic_hidden=(16,)),
                        TrainConfig(num_envs=4, env_steps_per_iter=2, updates_per_iter=1, batch_size=8,
                                    buffer_size=64, warmup_steps=0, eval_episodes=2))
  ts, m = tr.iteration(tr.initial_state())
  assert int(ts.iteration) == 1 and np.isfinite(float(m["td3/critic_loss"]))


def test_checkpoints_from_before_impl_still_match_the_configs():
  """A saved config without the fields added since (impl, warp_worlds) compares equal at defaults."""
  from mjx_quad.train import run_dir
  from mjx_quad.config import TD3Config
  from mjx_quad.config_json import to_jsonable
  now = {"env": to_jsonable(EnvConfig()), "td3": to_jsonable(TD3Config())}
  old = {"env": {k: v for k, v in now["env"].items() if k not in ("impl", "warp_worlds")}, "td3": now["td3"]}
  assert old != now and run_dir._with_defaults("configs", old) == now
  changed = {"env": dict(old["env"], kp=99.0), "td3": now["td3"]}
  assert run_dir._with_defaults("configs", changed) != now  # a real difference still shows
