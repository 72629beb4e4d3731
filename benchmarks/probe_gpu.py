"""Quick throughput probe (first GPU session): raw mjx.step ceiling vs env.step vs training iteration.

Prints control steps/s per row; superseded by benchmarks/run.py.
"""
import sys, time, json
import jax, jax.numpy as jnp
from mujoco import mjx
import mjx_quad
from mjx_quad import training
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig


def timeit(fn, state, n):
  state = fn(state); jax.block_until_ready(state)
  t = time.time()
  for _ in range(n):
    state = fn(state)
  jax.block_until_ready(state)
  return (time.time() - t) / n


rows = []
for N in [int(x) for x in sys.argv[1:]] or [2048, 8192]:
  env = mjx_quad.AutoReset(mjx_quad.QuadrupedEnv(EnvConfig(fault="random")))
  base = env.env
  s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), N))
  m = base.mjx_model
  def raw(d):
    def sub(d, _):
      return mjx.step(m, d), None
    return jax.lax.scan(sub, d, None, length=base.substeps)[0]
  raw_j = jax.jit(jax.vmap(raw))
  t0 = time.time(); d = raw_j(s.pipeline_state); jax.block_until_ready(d); c_raw = time.time() - t0
  dt_raw = timeit(raw_j, s.pipeline_state, 20)
  step = jax.jit(lambda st, k: jax.vmap(env.step)(st, jax.random.uniform(k, (N, 12), minval=-1, maxval=1)))
  k = jax.random.PRNGKey(1)
  t0 = time.time(); s2 = step(s, k); jax.block_until_ready(s2); c_env = time.time() - t0
  dt_env = timeit(lambda st: step(st, k), s, 20)
  rows.append(dict(num_envs=N, ceiling=N / dt_raw, env=N / dt_env, compile_raw_s=c_raw, compile_env_s=c_env))
  print(json.dumps(rows[-1]), flush=True)
print("device", jax.devices()[0].device_kind)
