"""Shared, session-scoped MJX environments and their compiled functions.

MJX compiles slowly on CPU (~15-20 s for one jitted, vmapped `env.step`), so
every compiled function lives here, is built once per session, and is warmed
up in the fixture (the compile shows up as fixture setup, not in a test).
All batched functions use the same batch size `NBATCH`, so one compilation
serves every test; anything that needs a per-robot fault passes a batched
`FaultState` to `reset` (the fault is part of the state, not of the compiled
function).

Fixture names are specific (`env_none`, `jit_step`, ...) so that they do not
collide with fixtures of other test modules.
"""
from __future__ import annotations

import os
import shutil
import tempfile

# One persistent XLA compilation cache for the whole session, set before jax starts: the
# train.py / eval.py subprocesses inherit it, so a resume or a second CLI run with the same
# shapes loads what an earlier one compiled instead of compiling MJX again. Fresh per session
# (nothing carries over between CI runs) unless JAX_COMPILATION_CACHE_DIR is already set.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
  os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="mjx_quad_test_cache_")
# XLA with its expensive optimisation passes off (the suite runs on the CPU and is compile bound:
# tiny batches, few steps; 1300 s -> 962 s on 2 cores); the train.py / eval.py subprocesses inherit
# them. An XLA_FLAGS that sets either flag itself is left as it is.
_flags = os.environ.get("XLA_FLAGS", "")
if "--xla_backend_optimization_level" not in _flags and "--xla_llvm_disable_expensive_passes" not in _flags:
  os.environ["XLA_FLAGS"] = (_flags + " --xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true").strip()
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")

import jax  # noqa: E402  (after the cache settings above)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mjx_quad.sim import faults, robot  # noqa: E402
from mjx_quad.sim.auto_reset import AutoReset  # noqa: E402
from mjx_quad.config import EnvConfig, FaultConfig  # noqa: E402
from mjx_quad.sim.env import QuadrupedEnv  # noqa: E402

NBATCH = 4  # robots per batched call in every test (one compile per function)
NJ = robot.NUM_JOINTS


# The files of 15 s or more in a full `-n 2` run on 2 CPU cores, longest first (--durations, each
# file's tests summed). `--dist loadfile` hands the files out in the collection's order; xdist's
# own order (most tests first) left one-test files such as test_crash (200 s) to start last, while
# the other worker ran dry (1101 s; 230 s of it one worker alone). Longest first, the two workers
# end within a few seconds of each other. A file not named here goes after them, most tests first.
LONG_FILES = ("test_benchmarks.py", "test_training.py", "test_crash.py", "test_links.py", "test_distributed.py",
              "test_eval.py", "test_population.py", "test_fault_mix.py", "test_robustness.py", "test_history.py",
              "test_warp.py", "test_td3.py", "test_path_obs.py", "test_robot_spec.py", "test_divergence.py",
              "test_faults.py", "test_env.py", "test_gait_stop.py", "test_nstep.py", "test_eval_pairs.py",
              "test_resume.py", "test_gait_confirm.py", "test_commands.py", "test_replay.py", "test_td3_learns.py",
              "test_compile_cache.py", "test_run_lock.py")


def pytest_configure(config):
  if hasattr(config.option, "loadscopereorder"):  # pytest-xdist: keep the order made below
    config.option.loadscopereorder = False


def pytest_collection_modifyitems(config, items):
  """The LONG_FILES first, in that order; the rest by their number of tests (xdist's own order,
  most first), each file's tests in their own order."""
  count = {}
  for it in items:
    count[it.path] = count.get(it.path, 0) + 1
  rank = {name: i for i, name in enumerate(LONG_FILES)}
  items.sort(key=lambda it: (rank.get(it.path.name, len(LONG_FILES)), -count[it.path]))


def pytest_unconfigure(config):
  if _OWN_CACHE:
    shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


def _stack(trees):
  return jax.tree.map(lambda *x: jnp.stack(x), *trees)


def _warm(fn, *args):
  out = fn(*args)
  jax.block_until_ready(out)
  return fn


@pytest.fixture(scope="session")
def nbatch() -> int:
  return NBATCH


@pytest.fixture(scope="session")
def stack_faults():
  """list of per-robot FaultState (or spec strings) -> one batched FaultState."""

  def fn(items):
    return _stack([faults.parse(x) if isinstance(x, str) else x for x in items])

  return fn


@pytest.fixture(scope="session")
def rollout():
  """rollout(step_fn, state, actions[K, ...]) -> list of the K states after each step."""

  def fn(step_fn, state, actions):
    out = []
    for a in actions:
      state = step_fn(state, jnp.asarray(a, jnp.float32))
      out.append(state)
    jax.block_until_ready(state.obs)
    return out

  return fn


# ----- the healthy PD environment (episode 400 steps) -------------------------
@pytest.fixture(scope="session")
def env_none() -> QuadrupedEnv:
  return QuadrupedEnv(EnvConfig(fault="none"))


@pytest.fixture(scope="session")
def jit_reset(env_none):
  """jit(vmap(env.reset)): (keys[B]) or (keys[B], batched FaultState) -> State."""
  fn = jax.jit(jax.vmap(env_none.reset))
  return _warm(fn, jax.random.split(jax.random.PRNGKey(0), NBATCH))


@pytest.fixture(scope="session")
def jit_step(env_none, jit_reset):
  """jit(vmap(env.step)) for NBATCH robots."""
  fn = jax.jit(jax.vmap(env_none.step))
  s = jit_reset(jax.random.split(jax.random.PRNGKey(0), NBATCH))
  return _warm(fn, s, jnp.zeros((NBATCH, NJ)))


@pytest.fixture(scope="session")
def jit_reset_single(env_none):
  """Unbatched jit(env.reset): (key, FaultState) -> State of one robot."""
  fn = jax.jit(env_none.reset)
  return _warm(fn, jax.random.PRNGKey(0), faults.healthy())


@pytest.fixture(scope="session")
def jit_step_single(env_none, jit_reset_single):
  """Unbatched jit(env.step) of one robot (a second compilation: used by slow tests)."""
  fn = jax.jit(env_none.step)
  s = jit_reset_single(jax.random.PRNGKey(0), faults.healthy())
  return _warm(fn, s, jnp.zeros(NJ))


@pytest.fixture(scope="session")
def jit_torque(env_none):
  """jit(env.torque): (one robot's mjx.Data, action[12], FaultState) -> motor torque[12]."""
  return jax.jit(env_none.torque)


@pytest.fixture(scope="session")
def state_single(jit_reset):
  """One robot's State right after a reset (robot 0 of a batched reset)."""
  s = jit_reset(jax.random.split(jax.random.PRNGKey(0), NBATCH))
  return jax.tree.map(lambda x: x[0], s)


@pytest.fixture(scope="session")
def data_single(state_single):
  """One robot's mjx.Data right after a reset."""
  return state_single.pipeline_state


# ----- the 'random' fault spec (reset only: no physics compile) -----------------
NRANDOM = 256  # robots per reset of the random-fault env


@pytest.fixture(scope="session")
def env_random() -> QuadrupedEnv:
  return QuadrupedEnv(EnvConfig(fault="random", fault_sampler=FaultConfig(healthy_prob=0.25)))


@pytest.fixture(scope="session")
def jit_reset_random(env_random):
  """jit(vmap(env.reset)) of the 'random' env for NRANDOM keys."""
  fn = jax.jit(jax.vmap(env_random.reset))
  return _warm(fn, jax.random.split(jax.random.PRNGKey(0), NRANDOM))


# ----- AutoReset over a 10-step episode -----------------------------------------
@pytest.fixture(scope="session")
def env_auto10() -> AutoReset:
  return AutoReset(QuadrupedEnv(EnvConfig(fault="none", episode_steps=10)))


@pytest.fixture(scope="session")
def jit_auto_reset(env_auto10):
  fn = jax.jit(jax.vmap(env_auto10.reset))
  return _warm(fn, jax.random.split(jax.random.PRNGKey(0), NBATCH))


@pytest.fixture(scope="session")
def jit_auto_step(env_auto10, jit_auto_reset):
  fn = jax.jit(jax.vmap(env_auto10.step))
  s = jit_auto_reset(jax.random.split(jax.random.PRNGKey(0), NBATCH))
  return _warm(fn, s, jnp.zeros((NBATCH, NJ)))


# ----- direct-torque control with the matlab reward (one env, one compile) ------
@pytest.fixture(scope="session")
def env_torque_matlab() -> QuadrupedEnv:
  return QuadrupedEnv(EnvConfig(fault="none", control_mode="torque", reward="matlab"))


@pytest.fixture(scope="session")
def jit_reset_tm(env_torque_matlab):
  fn = jax.jit(jax.vmap(env_torque_matlab.reset))
  return _warm(fn, jax.random.split(jax.random.PRNGKey(0), NBATCH))


@pytest.fixture(scope="session")
def jit_step_tm(env_torque_matlab, jit_reset_tm):
  fn = jax.jit(jax.vmap(env_torque_matlab.step))
  s = jit_reset_tm(jax.random.split(jax.random.PRNGKey(0), NBATCH))
  return _warm(fn, s, jnp.zeros((NBATCH, NJ)))


@pytest.fixture(scope="session")
def random_actions():
  """random_actions(seed, steps) -> [steps, NBATCH, 12] uniform in [-1, 1] (numpy)."""

  def fn(seed, steps, batch=NBATCH):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, batch, NJ)).astype(np.float32)

  return fn
