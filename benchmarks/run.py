#!/usr/bin/env python
"""mjx_quad benchmark suite: prints a table and writes every figure to JSON.

  python benchmarks/run.py --suite all --num-envs 1024 2048 8192 --json out/bench.json
  python benchmarks/run.py --suite throughput --num-envs 256 1024 2048 4096 8192 16384 --profile
  python benchmarks/run.py --smoke --json /tmp/smoke.json        # every row, tiny, CPU, minutes

Suites (see benchmarks/README.md for what each row means):
  throughput  at each --num-envs: ceiling (raw mjx.step; _hold: PD-held standing robots), env,
              rollout, training (default G)
  scaling     training at G = f x K for each --utd factor (at --utd-num-envs), and memory at
              --memory-num-envs robots with a --memory-buffer transition buffer
  peers       ours (default recipe, --preset fast) vs Brax SAC and PPO at --peer-num-envs, --peer-budget
              each; all judged on the seed scenario: eval return and gait-eval success over time
  cpu         native MuJoCo (mujoco.rollout, all threads and 1) and our env on the host CPU
  gait        time from `python train.py` launch to the target return (--time-budget at most)
  all         all of the above (gait first: it needs the GPU before this process takes it)
--profile adds, at each --num-envs, the pieces of one iteration timed apart.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)

from benchmarks.report import HEADER, row_line  # noqa: E402
from benchmarks.suites import THROUGHPUT_ROWS, Bench  # noqa: E402
from mjx_quad.train.flags import _xla_options  # noqa: E402

SUITES = ("throughput", "scaling", "cpu", "peers", "gait")
SMOKE_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


def build_parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--suite", nargs="+", default=["throughput"], choices=SUITES + ("all",))
  p.add_argument("--num-envs", nargs="+", type=int, default=None,
                 help="robots per batch for throughput/profile [default: 256 1024 2048 4096 8192 16384; "
                 "--smoke: 4]")
  p.add_argument("--rows", nargs="+", default=None, choices=THROUGHPUT_ROWS,
                 help="throughput: only these rows, e.g. one a timed-out run lacks [all of them]")
  p.add_argument("--json", default=None, help="write every figure here [default: none]")
  p.add_argument("--smoke", action="store_true",
                 help="every row at tiny sizes on the CPU with fast-compiling XLA flags and a "
                 "compilation cache: checks the scripts run, the figures mean nothing")
  p.add_argument("--profile", action="store_true", help="time the pieces of one iteration at each --num-envs")
  p.add_argument("--repeats", type=int, default=None, help="timed repeats per figure (median) [5; smoke 2]")
  p.add_argument("--min-repeat-s", type=float, default=None,
                 help="calls per repeat are chosen so one repeat lasts about this long [0.3; smoke 0.02]")
  p.add_argument("--utd", nargs="+", type=float, default=[0.5, 1.0, 4.0],
                 help="scaling: G = factor x K updates per iteration (1 = the default G = K)")
  p.add_argument("--utd-num-envs", nargs="+", type=int, default=None,
                 help="scaling: robots for the update-ratio sweep [2048; smoke 4]")
  p.add_argument("--memory-num-envs", type=int, default=2048)
  p.add_argument("--memory-buffer", type=int, default=1_000_000)
  p.add_argument("--peer-num-envs", nargs="+", type=int, default=None, help="peers: robots [2048; smoke 4]")
  p.add_argument("--peer-methods", nargs="+", default=["ours", "sac", "ppo"], choices=["ours", "sac", "ppo"])
  p.add_argument("--peer-evals", type=int, default=8, help="peers: evaluations per run (the first at t = 0)")
  p.add_argument("--peer-ours-start", default=None, choices=["eval_first", "train_first"],
                 help="peers: ours' step-0 eval before training (its iteration compiling beside it), or "
                      "beside the first epoch [train_first on a GPU and in --smoke runs, else eval_first]")
  p.add_argument("--peer-ours-xla-options", default=(), type=_xla_options, metavar="NAME=VALUE,...",
                 help="peers: XLA compile options of ours' own jits (train.py --xla-options; the Brax "
                      "peers and the shared evaluator keep XLA's defaults) [none]")
  p.add_argument("--peer-ours-split-iteration", action="store_true",
                 help="peers: ours' iteration as two jits compiled side by side (train.py --split-iteration 1)")
  p.add_argument("--peer-eval-compile", default=None, choices=["serial", "parallel"],
                 help="peers: the yardstick's first eval compiles its return eval and its gait eval one "
                      "after the other, or the gait eval in a thread beside the return eval; alike for "
                      "every method [parallel on a GPU, serial on the CPU]")
  p.add_argument("--peer-budget", type=float, default=180.0,
                 help="peers: seconds of wall clock per method, compilation and evaluations included [180]")
  p.add_argument("--peer-gait-episodes", type=int, default=None,
                 help="peers: starts per case of the gait eval at each evaluation [16; smoke 2]")
  p.add_argument("--time-budget", type=float, default=45.0,
                 help="gait: seconds of wall clock (compile included) of the train.py run [45]")
  p.add_argument("--gait-num-envs", type=int, default=2048)
  p.add_argument("--gait-target", type=float, default=None, help="gait: target mean return [the reward's default]")
  p.add_argument("--gait-args", default="", help="gait: extra train.py arguments, one string")
  p.add_argument("--cpu-num-envs", nargs="+", type=int, default=None,
                 help="cpu: robots for our env on the host CPU [64; smoke 4]")
  p.add_argument("--native-num-envs", nargs="+", type=int, default=None,
                 help="cpu: robots for native MuJoCo [64 1024; smoke 8]")
  p.add_argument("--native-threads", nargs="+", type=int, default=None,
                 help="cpu: native thread counts [all cores and 1]")
  p.add_argument("--compile-cache", "--cache-dir", dest="cache_dir", default=None, metavar="DIR|none",
                 help="jax persistent compilation cache, as train.py/eval.py --compile-cache (compile "
                 "times then measure cache loads; --cache-dir is the old spelling) [off; smoke: a temp dir]")
  p.add_argument("--fail-fast", action="store_true", help="stop at the first failing row")
  p.add_argument("--robot", default=None, metavar="SPEC",
                 help="robot spec for the throughput/scaling/cpu rows (train.py --robot) [our robot]")
  p.add_argument("--impl", default="jax", choices=("jax", "warp"),
                 help="MJX implementation of the throughput/scaling/cpu rows (train.py --impl) [jax]")
  p.add_argument("--seed", type=int, default=0,
                 help="seed of the rows' robots and of each peer's training (one seed per run: run again "
                 "with another for a spread) [0]")
  return p


# (flag, least value): counts and budgets a run cannot use below these (checked before jax starts)
LEAST = (("num_envs", 1), ("repeats", 1), ("min_repeat_s", 0.0), ("utd", 0.0), ("utd_num_envs", 1),
         ("memory_num_envs", 1), ("memory_buffer", 1), ("peer_num_envs", 1), ("peer_evals", 2),
         ("peer_budget", 0.0), ("peer_gait_episodes", 1), ("time_budget", 0.0), ("gait_num_envs", 1),
         ("cpu_num_envs", 1), ("native_num_envs", 1), ("native_threads", 1), ("seed", 0))


def check(p: argparse.ArgumentParser, args) -> None:
  """One-line argparse error for the first flag with a value below its least (0.0: must be > 0)."""
  for name, least in LEAST:
    value = getattr(args, name)
    for v in value if isinstance(value, list) else [value]:
      if v is not None and (v <= 0.0 if isinstance(least, float) else v < least):
        what = "> 0" if isinstance(least, float) else f">= {least}"
        p.error(f"--{name.replace('_', '-')} {v:g} is not {what}")


def resolve(args) -> None:
  """Fills the size/repeat defaults that depend on --smoke."""
  s = args.smoke
  args.num_envs = args.num_envs or ([4] if s else [256, 1024, 2048, 4096, 8192, 16384])
  args.repeats = args.repeats or (2 if s else 5)
  args.min_repeat_s = args.min_repeat_s if args.min_repeat_s is not None else (0.02 if s else 0.3)
  args.utd_num_envs = args.utd_num_envs or ([4] if s else [2048])
  args.peer_num_envs = args.peer_num_envs or ([4] if s else [2048])
  args.peer_gait_episodes = args.peer_gait_episodes or (2 if s else 16)
  args.cpu_num_envs = args.cpu_num_envs or ([4] if s else [64])
  args.native_num_envs = args.native_num_envs or ([8] if s else [64, 1024])
  args.native_threads = args.native_threads or sorted({os.cpu_count() or 1, 1}, reverse=True)
  if s:
    args.utd = [1.0]  # one update ratio: every extra one is a full MJX compile on a CPU
    args.memory_num_envs = 4
  suites = set(args.suite)
  args.suites = list(SUITES) if "all" in suites else [x for x in SUITES if x in suites]
  if args.cache_dir == "none":
    args.cache_dir = None
  if s and args.cache_dir is None:
    args.cache_dir = os.path.join(tempfile.gettempdir(), "mjx_quad_bench_smoke_cache")


def setup_process(args) -> None:
  """Environment that must be set before jax initialises."""
  if args.smoke:
    os.environ.setdefault("XLA_FLAGS", SMOKE_XLA_FLAGS)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
  if args.cache_dir:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = args.cache_dir
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")


def main(argv=None) -> int:
  parser = build_parser()
  args = parser.parse_args(argv)
  check(parser, args)
  resolve(args)
  setup_process(args)
  bench = Bench(args)
  started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
  # gait first: train.py must find the GPU free (jax preallocates it in the first process)
  if "gait" in args.suites:
    bench.gait(None)
  import jax
  from benchmarks import rows, timing
  if args.smoke:
    opts = rows.Options(repeats=args.repeats, min_repeat_s=args.min_repeat_s, batch_size=16,
                        buffer_size=4096, robot=args.robot, impl=args.impl, seed=args.seed)
  else:
    opts = rows.Options(repeats=args.repeats, min_repeat_s=args.min_repeat_s, robot=args.robot, impl=args.impl,
                        seed=args.seed)
  sizes = [n for v in vars(args).values() if isinstance(v, list) for n in v if isinstance(n, int)]
  opts = dataclasses.replace(opts, warp_worlds=max([opts.warp_worlds] + sizes))  # the largest batch fits
  meta = timing.environment_facts(ROOT)
  meta.update(command=" ".join([os.path.basename(sys.executable)] + sys.argv), started=started,
              smoke=args.smoke, suites=args.suites, profile=args.profile,
              options={k: getattr(opts, k) for k in opts.__dataclass_fields__},
              compilation_cache=args.cache_dir)
  bench.meta = meta
  bench.say(f"mjx_quad benchmarks on {meta['device']} ({meta['platform']}), jax {meta['jax']}, mujoco "
            f"{meta['mujoco']}, mjx {meta['mujoco_mjx']}, brax {meta['brax']}, commit {meta['git_commit']}")
  bench.say(HEADER)
  for suite in args.suites:
    if suite != "gait":
      getattr(bench, suite)(opts)
  if args.profile and "throughput" not in args.suites:
    bench.profile_only(opts)
  meta["total_s"] = time.perf_counter() - bench.t0
  bench.say("")
  bench.say(HEADER)
  order = {"ceiling": 0, "ceiling_hold": 0.5, "env": 1, "env_hold": 1.5, "rollout": 2, "training": 3, "profile": 4, "memory": 5,
           "cpu_native": 6, "cpu_env": 7, "peer": 8, "gait": 9}
  for r in sorted(bench.rows, key=lambda r: (order.get(r["row"], 99), r.get("num_envs") or 0)):
    bench.say(row_line(r))
  bench.say(f"total {meta['total_s']:.1f}s, {len(bench.rows)} rows, {len(bench.errors)} errors")
  if args.json:
    bench.save(complete=True)
    bench.say(f"wrote {args.json}")
  return 1 if bench.errors else 0


if __name__ == "__main__":
  sys.exit(main())
