"""Deploy latency: one `mjx_quad.deploy.controller.Controller.step` on one CPU core.

A benchmark, not a test. The timed process is the robot computer's: it is pinned to one core
(os.sched_setaffinity), runs BLAS with one thread, and imports numpy and the Controller only.
Without --policy, a random-init onboard actor of the training width (TD3Config.actor_hidden,
256 x 256) with fault flags and a history of --history steps is exported first, in a subprocess
(that one imports jax / MuJoCo to build the env's observation layout). Each timed step is a
full call: reading validation, quaternion -> gravity, joint reordering, observation, normaliser,
MLP, clip, targets. The target (issue 52: <= 0.2 ms) is judged on the median; the p99 and max
are printed beside it with the machine's load average, which sets them on a shared machine.
Prints a table and writes JSON with --json.

  PYTHONPATH=. python benchmarks/deploy_latency.py [--policy DIR] [--steps 20000] [--core 0]
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # before numpy
  os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

TARGET_MS = 0.2
SDK_JOINTS = tuple(f"{leg}_{k}" for leg in ("FL", "FR", "RL", "RR") for k in ("abd", "hip", "knee"))


def export_random_policy(path: str, history: int) -> None:
  """A random-init actor of the training width for the onboard observation (jax, MuJoCo)."""
  import jax
  from mjx_quad.agent import td3
  from mjx_quad.config import EnvConfig, TD3Config
  from mjx_quad.deploy import export
  from mjx_quad.sim.env import QuadrupedEnv
  env = QuadrupedEnv(EnvConfig(obs="onboard", history=history, observe_fault=True))
  cfg = TD3Config()
  nets = td3.make_networks(env.action_size, cfg)
  state = td3.init(jax.random.PRNGKey(0), env.observation_size, env.action_size, nets, cfg)
  rng = np.random.default_rng(0)
  d = env.observation_size
  stats = argparse.Namespace(mean=rng.normal(0, 0.1, d), var=rng.uniform(0.1, 1.0, d))
  export.save_policy(path, jax.device_get(state.actor_params), env=env, obs_stats=stats,
                     extra={"note": "benchmark: untrained actor"})


def readings(n: int, seed: int = 0, ctrl=None):
  """n plausible sensor readings (standing, perturbed), made before the clock starts; with `ctrl`,
  only what its policy observes (fault flags, the estimator's velocity, a command)."""
  rng = np.random.default_rng(seed)
  home = np.tile([0.0, 0.9, -1.8], 4)
  out = []
  for _ in range(n):
    q = np.r_[1.0, rng.normal(0, 0.05, 3)]
    x = dict(quat=q / np.linalg.norm(q), gyro=rng.normal(0, 0.3, 3),
             joint_pos=home + rng.normal(0, 0.1, 12), joint_vel=rng.normal(0, 2.0, 12))
    if ctrl is None or ctrl.observes_fault:
      x.update(fault_free=np.eye(12)[2] * (rng.random() < 0.5), fault_locked=np.zeros(12))
    if ctrl is not None and ctrl.observes_body_vel:
      x["body_vel"] = np.r_[0.2, 0.0, 0.0] + rng.normal(0, 0.05, 3)
    if ctrl is not None and ctrl.observes_command:
      x["command"] = np.r_[0.2, 0.0, 0.0]
    out.append(x)
  return out


def time_steps(ctrl, data, warmup: int) -> np.ndarray:
  for x in data[:warmup]:
    ctrl.step(**x)
  ctrl.reset()
  times = np.empty(len(data))
  clock = time.perf_counter_ns
  for i, x in enumerate(data):
    t0 = clock()
    ctrl.step(**x)
    times[i] = clock() - t0
  return times * 1e-6  # ms


def time_policy(ctrl, n: int) -> np.ndarray:
  """The normaliser + MLP alone (Policy.__call__) on one observation: the floor of a step."""
  obs = ctrl.obs.copy()
  times = np.empty(n)
  for i in range(n):
    t0 = time.perf_counter_ns()
    ctrl.policy(obs)
    times[i] = time.perf_counter_ns() - t0
  return times * 1e-6


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--policy", help="an exported onboard policy (default: a random-init one)")
  p.add_argument("--history", type=int, default=2, help="history steps of the default policy (2)")
  p.add_argument("--steps", type=int, default=20000, help="timed control steps (20000)")
  p.add_argument("--warmup", type=int, default=500)
  p.add_argument("--core", type=int, default=None, help="the CPU core to pin to (default: the first allowed)")
  p.add_argument("--json", help="write the figures here")
  p.add_argument("--export-only", help=argparse.SUPPRESS)
  args = p.parse_args(argv)
  if args.export_only:
    export_random_policy(args.export_only, args.history)
    return 0
  core = args.core if args.core is not None else min(os.sched_getaffinity(0))
  os.sched_setaffinity(0, {core})
  from mjx_quad.deploy.controller import Controller
  with tempfile.TemporaryDirectory() as tmp:
    path = args.policy
    if path is None:
      path = os.path.join(tmp, "policy")
      subprocess.run([sys.executable, os.path.abspath(__file__), "--export-only", path,
                      "--history", str(args.history)], check=True,
                     env=dict(os.environ, JAX_PLATFORMS="cpu"))
    ctrl = Controller(path, joint_names=SDK_JOINTS)
    data = readings(args.steps, ctrl=ctrl)
    step_ms = time_steps(ctrl, data, args.warmup)
    net_ms = time_policy(ctrl, args.steps)
    layers = [(l["in"], l["out"]) for l in ctrl.policy.meta["network"]["layers"]]
  heavy = [m for m in ("jax", "mujoco", "mjx_quad.sim") if m in sys.modules]
  res = {
      "bench": "deploy_latency", "core": core, "cpu": platform.processor() or platform.machine(),
      "numpy": np.__version__, "obs_size": ctrl.obs_size, "layers": layers, "steps": args.steps,
      "step_ms": {"median": float(np.median(step_ms)), "mean": float(step_ms.mean()),
                  "p99": float(np.percentile(step_ms, 99)), "max": float(step_ms.max())},
      "policy_ms_median": float(np.median(net_ms)),
      "target_ms": TARGET_MS, "meets_target": bool(np.median(step_ms) <= TARGET_MS),
      "imported": heavy, "load_average_1min": os.getloadavg()[0],
  }
  print(f"Controller.step on core {core} ({res['cpu']}), obs {ctrl.obs_size}, MLP {layers}, "
        f"{args.steps} steps, load average {res['load_average_1min']:.2f} over {os.cpu_count()} cores")
  print("| median ms | mean ms | p99 ms | max ms | normaliser + MLP alone (median ms) | target |")
  print("| ---: | ---: | ---: | ---: | ---: | --- |")
  s = res["step_ms"]
  print(f"| {s['median']:.4f} | {s['mean']:.4f} | {s['p99']:.4f} | {s['max']:.3f} | "
        f"{res['policy_ms_median']:.4f} | median <= {TARGET_MS} ms: {'yes' if res['meets_target'] else 'NO'} |")
  if heavy:
    print(f"warning: the timed process imported {heavy}")
  if args.json:
    with open(args.json, "w") as f:
      json.dump(res, f, indent=1)
  return 0


if __name__ == "__main__":
  sys.exit(main())
