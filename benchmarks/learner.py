#!/usr/bin/env python
"""The learner's ceiling: the TD3 update alone, without physics.

  python benchmarks/learner.py --json out/learner.json                  # GPU grid
  python benchmarks/learner.py --batch 32768 --width 1024 --dtype bfloat16
  python benchmarks/learner.py --smoke                                  # tiny, CPU
  python benchmarks/learner.py --delay unrolled cond                    # both actor-step forms
  python benchmarks/learner.py --population 1 4 --delay unrolled cond   # P learners vmapped in one jit

For each batch B x hidden width W (actor and both critics W x W) x compute dtype (float32 /
bfloat16 matmuls; parameters and Adam states stay float32), one jitted call runs G = 8
`td3.updates_scan` updates on a [G, B] block of random transitions (72 observations, 12
actions, as the env's). Rows: updates/s, samples/s, and the achieved matmul FLOP/s as a share
of the card's dense peak for that dtype. With --population P, P learners (each its own
parameters, optimiser states and [G, B] block) are vmapped in one call, as `train.py
--population` does; updates/s and samples/s then count every learner's (P x one learner's rate).
The JSON is rewritten after every row, so a run cut short keeps the rows it finished.

FLOPs per update, counted from the layer shapes (2 FLOPs per multiply-add, matmuls only):
  target: actor'(s') forward + two critics'(s', a') forward         A + 2C
  critic step: two critics forward + backward (backward = 2x forward)  3 * 2C
  actor step (every policy_delay-th update): actor fwd+bwd (3A) + critic 1 fwd+bwd wrt a (3C)
with A = 2 B (72 W + W W + 12 W), C = 2 B (84 W + W W + W).
Dense peaks (NVIDIA datasheets, SXM): H100 / H200: float32 via TF32 494.7 TFLOP/s, bfloat16
989.4 TFLOP/s (JAX's default float32 matmul on these cards uses TF32).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)

PEAK_TFLOPS = {"H100": {"float32": 494.7, "bfloat16": 989.4}, "H200": {"float32": 494.7, "bfloat16": 989.4}}
OBS, ACT, G = 72, 12, 8


def update_flops(batch: int, width: int, policy_delay: int = 2) -> float:
  a = 2.0 * batch * (OBS * width + width * width + ACT * width)
  c = 2.0 * batch * ((OBS + ACT) * width + width * width + width)
  return (a + 2 * c) + 3 * 2 * c + (3 * a + 3 * c) / policy_delay


def peak(device_kind: str, dtype: str):
  for name, p in PEAK_TFLOPS.items():
    if name in device_kind:
      return p[dtype] * 1e12
  return None


def row(batch: int, width: int, dtype: str, repeats: int, min_repeat_s: float, unroll_delay: bool = True,
        population: int = 1):
  import jax
  import jax.numpy as jnp
  from benchmarks import timing
  from mjx_quad.agent import td3
  from mjx_quad.config import TD3Config
  from mjx_quad.agent.replay import Transition

  cfg = TD3Config(actor_hidden=(width, width), critic_hidden=(width, width), compute_dtype=dtype)
  nets = td3.make_networks(ACT, cfg)
  k = jax.random.split(jax.random.PRNGKey(0), 6)
  P = population
  lead = (P, G, batch) if P > 1 else (G, batch)
  state = (jax.vmap(lambda key: td3.init(key, OBS, ACT, nets, cfg))(jax.random.split(k[0], P)) if P > 1
           else td3.init(k[0], OBS, ACT, nets, cfg))
  batches = Transition(obs=jax.random.normal(k[1], lead + (OBS,)),
                       action=jax.random.uniform(k[2], lead + (ACT,), minval=-1, maxval=1),
                       reward=jax.random.normal(k[3], lead),
                       next_obs=jax.random.normal(k[4], lead + (OBS,)),
                       terminated=(jax.random.uniform(k[5], lead) < 0.01).astype(jnp.float32),
                       truncated=jnp.zeros(lead))

  def one(s, b, key):
    return td3.updates_scan(s, b, key, nets, cfg, unroll_delay=unroll_delay)[0]

  def step(carry):
    s, key = carry
    key, sub = jax.random.split(key)
    s = jax.vmap(one)(s, batches, jax.random.split(sub, P)) if P > 1 else one(s, batches, sub)
    return s, key

  m = timing.measure(jax.jit(step), (state, jax.random.PRNGKey(1)), repeats=repeats, min_repeat_s=min_repeat_s)
  kind = jax.devices()[0].device_kind
  ups = P * G / m.call_s
  flops = update_flops(batch, width, cfg.policy_delay) * ups
  pk = peak(kind, dtype)
  return {"row": "learner", "device": kind, "batch": batch, "width": width, "dtype": dtype,
          "delay": "unrolled" if unroll_delay else "cond", "population": P,
          "updates_per_s": ups, "samples_per_s": ups * batch, "tflops": flops / 1e12,
          "share_of_peak": flops / pk if pk else None, "compile_s": m.compile_s, "call_s": m.call_s}


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--batch", nargs="+", type=int, default=[8192, 32768, 65536])
  p.add_argument("--width", nargs="+", type=int, default=[256, 512, 1024])
  p.add_argument("--dtype", nargs="+", default=["float32", "bfloat16"], choices=["float32", "bfloat16"])
  p.add_argument("--delay", nargs="+", default=["unrolled"], choices=["unrolled", "cond"],
                 help="the delayed actor step as unrolled blocks (td3.updates_scan's default) or lax.cond")
  p.add_argument("--population", nargs="+", type=int, default=[1],
                 help="learners vmapped in one call (train.py --population) [1]")
  p.add_argument("--repeats", type=int, default=5)
  p.add_argument("--min-repeat-s", type=float, default=0.3)
  p.add_argument("--json", default=None)
  p.add_argument("--smoke", action="store_true", help="batch 64, width 16, 2 repeats: checks the script runs")
  args = p.parse_args(argv)
  bad = [n for n in args.batch + args.width + args.population if n < 1]
  if bad or args.repeats < 1:
    print(f"error: --batch/--width/--population/--repeats must be >= 1, got {(bad or [args.repeats])[0]}",
          file=sys.stderr)
    return 2
  if args.smoke:
    args.batch, args.width, args.repeats, args.min_repeat_s = [64], [16], 2, 0.01
  rows = []
  print(f"{'batch':>7} {'width':>6} {'dtype':>9} {'delay':>8} {'P':>3} {'updates/s':>10} {'samples/s':>13} "
        f"{'TFLOP/s':>8} {'of peak':>8}")
  for b in args.batch:
    for w in args.width:
      for dt in args.dtype:
        for pop in args.population:
          for dl in args.delay:
            r = row(b, w, dt, args.repeats, args.min_repeat_s, dl == "unrolled", pop)
            rows.append(r)
            share = "-" if r["share_of_peak"] is None else f"{r['share_of_peak']:.1%}"
            print(f"{b:>7} {w:>6} {dt:>9} {dl:>8} {pop:>3} {r['updates_per_s']:>10,.0f} {r['samples_per_s']:>13,.0f} "
                  f"{r['tflops']:>8.1f} {share:>8}", flush=True)
            if args.json:
              _write_json(args.json, rows)
  return 0


def _write_json(path: str, rows) -> None:
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump({"rows": rows}, f, indent=1)
  os.replace(tmp, path)


if __name__ == "__main__":
  sys.exit(main())
