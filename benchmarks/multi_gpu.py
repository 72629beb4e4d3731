#!/usr/bin/env python
"""Weak scaling of the training iteration over devices (mjx_quad.train.distributed, GSPMD).

For N = 1, 2, 4, ... up to jax.device_count() (or --devices 1,2,8): one Trainer of
N x --robots-per-device robots, N x --batch-per-device minibatch and N x --buffer-per-device
replay rows, sharded over the first N devices by `distributed.shard`, timed as
benchmarks/timing.measure times every row (AOT compile apart, warm-up until the update
branch runs, median of repeats). Reports env steps/s (robot control steps, all devices),
per device, and the scaling efficiency throughput(N) / (N x throughput(1)), throughput(1)
being the same sharded program on one device. A last row ('1 plain') times the unsharded
Trainer on one device (train.py --devices 1), to show what the sharded path costs there.

  python benchmarks/multi_gpu.py                                  # all GPUs, 2048 robots each
  python benchmarks/multi_gpu.py --smoke --cpu-devices 4          # tiny, 4 fake CPU devices

Writes the table to stdout and a JSON file (--out) with the device names and counts.
Standalone: not part of benchmarks/run.py or the test suite.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SMOKE = {"robots_per_device": 4, "batch_per_device": 8, "buffer_per_device": 64, "env_steps_per_iter": 2,
         "updates_per_iter": 2, "repeats": 2, "min_repeat_s": 0.05}


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--robots-per-device", type=int, default=2048)
  p.add_argument("--batch-per-device", type=int, default=8192, help="minibatch rows per device per update")
  p.add_argument("--buffer-per-device", type=int, default=1_000_000, help="replay rows per device")
  p.add_argument("--env-steps-per-iter", type=int, default=8, help="K")
  p.add_argument("--updates-per-iter", type=int, default=8, help="G")
  p.add_argument("--fault", default="FR_knee:free")
  p.add_argument("--devices", default=None, help="comma-separated device counts [default: 1, 2, 4, ... "
                 "up to jax.device_count(), and the count itself]")
  p.add_argument("--repeats", type=int, default=5)
  p.add_argument("--min-repeat-s", type=float, default=0.5)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--no-unsharded", action="store_true",
                 help="skip the extra 1-device row of the plain (unsharded) Trainer, today's train.py "
                 "--devices 1, which shows what the sharded code path costs on one device")
  p.add_argument("--smoke", action="store_true", help=f"tiny sizes ({SMOKE})")
  p.add_argument("--cpu-devices", type=int, default=None,
                 help="run on this many fake CPU devices (sets JAX_PLATFORMS=cpu and "
                 "--xla_force_host_platform_device_count before jax starts)")
  p.add_argument("--out", default="multi_gpu.json", help="JSON results file")
  args = p.parse_args(argv)
  if args.smoke:
    for k, v in SMOKE.items():
      if getattr(args, k) == p.get_default(k):
        setattr(args, k, v)
  return args


def device_counts(spec, available: int):
  if spec:
    counts = sorted({int(x) for x in spec.split(",")})
    bad = [n for n in counts if n <= 0 or n > available]
    if bad:
      raise SystemExit(f"error: --devices {spec}: counts must be in 1..{available}, got {bad}")
    return counts
  counts, n = [], 1
  while n <= available:
    counts.append(n)
    n *= 2
  if counts[-1] != available:
    counts.append(available)
  return counts


def one_row(n: int, args, base_rate=None, sharded: bool = True):
  import jax
  from benchmarks import timing
  from mjx_quad.train import distributed, trainer as training
  from mjx_quad.config import EnvConfig, TD3Config, TrainConfig

  mesh = distributed.make_mesh(n)
  tc = TrainConfig(num_envs=args.robots_per_device * n, batch_size=args.batch_per_device * n,
                   buffer_size=args.buffer_per_device * n, env_steps_per_iter=args.env_steps_per_iter,
                   updates_per_iter=args.updates_per_iter, warmup_steps=0, seed=args.seed)
  trainer = training.Trainer(EnvConfig(fault=args.fault), TD3Config(), tc, num_shards=n)
  if sharded:
    distributed.shard(trainer, mesh)
  ts = trainer.init(jax.random.PRNGKey(args.seed))
  per_shard_batch = tc.batch_size // n

  def fill(compiled, out):  # iterate until every ring holds a minibatch share: the update branch runs
    while int(jax.device_get(out[0].buffer.size).min()) < per_shard_batch:
      out = compiled(out[0])
    return out

  m = timing.measure(trainer.iteration, ts, repeats=args.repeats, min_repeat_s=args.min_repeat_s,
                     select=lambda out: out[0], before_timing=fill)
  ts, metrics = m.state
  steps = tc.num_envs * tc.env_steps_per_iter
  rate = steps / m.call_s
  mem = {}
  for d in mesh.devices.flat:
    try:
      st = d.memory_stats() or {}
    except Exception:
      st = {}
    if "peak_bytes_in_use" in st:
      mem[str(d.id)] = st["peak_bytes_in_use"] / 2**20
  row = {"devices": n, "sharded": sharded, "device_ids": [d.id for d in mesh.devices.flat],
         "device_kind": mesh.devices.flat[0].device_kind, "num_envs": tc.num_envs,
         "robots_per_device": args.robots_per_device, "batch_size": tc.batch_size,
         "buffer_size": tc.buffer_size, "env_steps_per_iter": tc.env_steps_per_iter,
         "updates_per_iter": tc.updates_per_iter, "iteration_s": m.call_s, "env_steps_per_s": rate,
         "env_steps_per_s_per_device": rate / n,
         "samples_per_s": tc.updates_per_iter * tc.batch_size / m.call_s,
         "efficiency": (rate / (n * base_rate)) if base_rate else (1.0 if n == 1 else None),
         "critic_loss": float(metrics["td3/critic_loss"]), "peak_mib_per_device": mem, **m.summary()}
  del ts, metrics, m
  return row


def main(argv=None) -> int:
  args = parse_args(argv)
  if args.cpu_devices:
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split()
             if not f.startswith("--xla_force_host_platform_device_count")]
    os.environ["XLA_FLAGS"] = " ".join(flags + [f"--xla_force_host_platform_device_count={args.cpu_devices}"])
    os.environ["JAX_PLATFORMS"] = "cpu"
  sys.path.insert(0, ROOT)
  from mjx_quad.train import distributed
  distributed.maybe_initialize_distributed()
  import jax
  from benchmarks import timing

  counts = device_counts(args.devices, jax.device_count())
  if 1 not in counts:
    counts = [1] + counts  # the efficiency baseline
  facts = timing.environment_facts(ROOT)
  print(f"multi_gpu: {jax.device_count()} x {jax.devices()[0].device_kind} ({jax.default_backend()}); "
        f"{args.robots_per_device} robots, batch {args.batch_per_device}, buffer {args.buffer_per_device:,d} "
        f"per device; K={args.env_steps_per_iter}, G={args.updates_per_iter}; fault {args.fault}", flush=True)
  rows, base = [], None
  for n in counts:
    t0 = time.time()
    try:
      row = one_row(n, args, base)
    except Exception as e:  # e.g. out of memory at one size: keep the others
      row = {"devices": n, "error": f"{type(e).__name__}: {str(e)[:500]}"}
      print(f"  N={n}: {row['error']}", flush=True)
    else:
      if n == 1:
        base = row["env_steps_per_s"]
        row["efficiency"] = 1.0
      print(f"  N={n}: {row['env_steps_per_s']:,.0f} env steps/s, efficiency "
            f"{row['efficiency'] if row['efficiency'] is None else format(row['efficiency'], '.3f')} "
            f"(compile {row['compile_s']:.1f}s, {time.time() - t0:.0f}s in all)", flush=True)
    rows.append(row)
  if not args.no_unsharded:
    try:
      row = one_row(1, args, base, sharded=False)
      print(f"  N=1 unsharded (plain jit): {row['env_steps_per_s']:,.0f} env steps/s", flush=True)
    except Exception as e:
      row = {"devices": 1, "sharded": False, "error": f"{type(e).__name__}: {str(e)[:500]}"}
    rows.append(row)

  print()
  print(f"{'devices':>7} {'robots':>8} {'batch':>7} {'iter ms':>9} {'env steps/s':>13} {'per device':>12} "
        f"{'efficiency':>10}")
  for r in rows:
    if "error" in r:
      print(f"{r['devices']:>7} error: {r['error'][:60]}")
      continue
    eff = "n/a" if r["efficiency"] is None else f"{r['efficiency']:.3f}"
    label = f"{r['devices']}" + ("" if r.get("sharded", True) else " plain")
    print(f"{label:>7} {r['num_envs']:>8,d} {r['batch_size']:>7,d} {1e3 * r['iteration_s']:>9.2f} "
          f"{r['env_steps_per_s']:>13,.0f} {r['env_steps_per_s_per_device']:>12,.0f} {eff:>10}")
  out = {"benchmark": "multi_gpu", "scaling": "weak (fixed robots, batch and buffer per device)",
         "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "smoke": args.smoke,
         "device_count": jax.device_count(), "process_count": jax.process_count(),
         "device_names": [f"{d.platform}:{d.id} {d.device_kind}" for d in jax.devices()],
         "options": vars(args), "facts": facts, "rows": rows}
  if jax.process_index() == 0:
    with open(args.out, "w") as f:
      json.dump(out, f, indent=1, default=str)
    print(f"\nwrote {args.out}")
  return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
  sys.exit(main())
