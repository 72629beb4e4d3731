#!/usr/bin/env python
"""MuJoCo Warp against MJX-JAX: the ratio of every rate row two `benchmarks/run.py` JSONs share.

The warp-lang wheel reaches the GPU machine in parts over consecutive calls, and JAX's rows at
1k-16k robots fill most of one call, so the two implementations run as two commands on the same
warm machine:

  python benchmarks/run.py --suite throughput --num-envs 1024 4096 16384 --repeats 3 --json jax.json
  python benchmarks/run.py --suite throughput --impl warp --num-envs 1024 4096 16384 --repeats 3 --json warp.json
  python benchmarks/impl_ratio.py jax.json warp.json [--json ratio.json]

Prints, per robot count, each row's env steps/s on both and warp / jax, then each implementation's
own shares (env / ceiling, rollout / ceiling, env_hold / ceiling_hold: how much of the physics'
rate the env keeps). Rows are matched by (row, robots, updates per iteration, batch). Refuses, with
a one-line error, files that are not one JAX and one Warp run, or whose device, host name, host
CPU, sizes (--smoke), jax / mujoco / mujoco-mjx versions, XLA_FLAGS or workload options differ (all
options but the implementation, Warp's buffer size and the repeats): their times do not compare.
It cannot tell two machines of one kind apart: run both on the same warm machine.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Any, Dict, List, Tuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
  sys.path.insert(0, ROOT)

from benchmarks import merge_peers  # noqa: E402  (loading run.py JSONs, the same-machine check)

RATE_ROWS = ("ceiling", "ceiling_hold", "env", "env_hold", "rollout", "training")
SHARES = (("env", "ceiling"), ("rollout", "ceiling"), ("env_hold", "ceiling_hold"))
# options that may differ between the two runs: the implementation and Warp's contact-buffer size
# (warp_worlds: run.py sizes it for the largest batch; JAX ignores it), and how long each figure is
# timed (repeats of at least min_repeat_s; the median is reported), not what is timed
FREE_OPTIONS = ("impl", "warp_worlds", "repeats", "min_repeat_s")


def _impl(run: Dict[str, Any]) -> str:
  return (run["meta"].get("options") or {}).get("impl", "jax")


def _rates(run: Dict[str, Any]) -> Dict[Tuple, float]:
  """(row, robots, updates_per_iter, batch_size) -> env steps/s, for the finite rate rows."""
  out = {}
  for r in run["rows"]:
    v = r.get("env_steps_per_s")
    if r.get("row") in RATE_ROWS and isinstance(v, (int, float)) and math.isfinite(v) and v > 0:
      out[(r["row"], r["num_envs"], r.get("updates_per_iter"), r.get("batch_size"))] = float(v)
  return out


def compare(jax_run: Dict[str, Any], warp_run: Dict[str, Any]) -> Dict[str, Any]:
  """{"meta", "ratios": [{row, num_envs, jax, warp, ratio}], "shares": [{impl, num_envs, share, value}]}."""
  impls = (_impl(jax_run), _impl(warp_run))
  if impls != ("jax", "warp"):
    raise ValueError(f"expected a jax run then a warp run, got impl {impls[0]!r} then {impls[1]!r}")
  # the machine itself cannot be told apart (lent machines share a host name): its device, software
  # and flags can
  merge_peers.require_same((jax_run, warp_run), (
      ("device", "devices"), ("host", "machines"), ("cpu_model", "host CPUs"), ("smoke", "sizes (--smoke)"),
      ("jax", "jax versions"), ("mujoco", "mujoco versions"), ("mujoco_mjx", "mujoco-mjx versions"),
      ("xla_flags", "XLA_FLAGS")))
  opts = [{k: v for k, v in (r["meta"].get("options") or {}).items() if k not in FREE_OPTIONS}
          for r in (jax_run, warp_run)]
  if opts[0] != opts[1]:
    diff = sorted(k for k in set(opts[0]) | set(opts[1]) if opts[0].get(k) != opts[1].get(k))
    raise ValueError(f"the runs' options differ in {', '.join(diff)}: their times do not compare")
  rj, rw = _rates(jax_run), _rates(warp_run)
  both = sorted(set(rj) & set(rw), key=lambda k: (k[1], RATE_ROWS.index(k[0]), str(k[2:])))
  if not both:
    raise ValueError("the two runs share no rate row (row and robot count): nothing to compare")
  ratios = [{"row": k[0], "num_envs": k[1], "updates_per_iter": k[2], "batch_size": k[3],
             "jax": rj[k], "warp": rw[k], "ratio": rw[k] / rj[k]} for k in both]
  shares = []
  for impl, rates in (("jax", rj), ("warp", rw)):
    by = {(k[0], k[1]): v for k, v in rates.items() if k[0] != "training"}
    for n in sorted({k[1] for k in rates}):
      for num, den in SHARES:
        if (num, n) in by and (den, n) in by:
          shares.append({"impl": impl, "num_envs": n, "share": f"{num} / {den}", "value": by[num, n] / by[den, n]})
  meta = {k: jax_run["meta"].get(k) for k in ("device", "host", "smoke")}
  meta["runs"] = [{k: r["meta"].get(k) for k in ("command", "started", "git_commit")} for r in (jax_run, warp_run)]
  return {"meta": meta, "ratios": ratios, "shares": shares,
          "only_jax": [list(k) for k in sorted(set(rj) - set(rw), key=str)],
          "only_warp": [list(k) for k in sorted(set(rw) - set(rj), key=str)]}


def table(result: Dict[str, Any]) -> List[str]:
  """Markdown lines: the ratio table, then the shares."""
  lines = [f"MuJoCo Warp / MJX-JAX on {result['meta']['device']} (env steps/s)", "",
           "| robots | row | jax | warp | warp / jax |", "| ---: | --- | ---: | ---: | ---: |"]
  for r in result["ratios"]:
    name = r["row"] + (f" (G = {r['updates_per_iter']}, B = {r['batch_size']})" if r["row"] == "training" else "")
    lines.append(f"| {r['num_envs']:,} | {name} | {r['jax']:,.0f} | {r['warp']:,.0f} | {r['ratio']:.2f}x |")
  lines += ["", "| impl | robots | share | value |", "| --- | ---: | --- | ---: |"]
  lines += [f"| {s['impl']} | {s['num_envs']:,} | {s['share']} | {100 * s['value']:.1f} % |" for s in result["shares"]]
  for impl in ("jax", "warp"):
    if result[f"only_{impl}"]:
      lines.append(f"(rows only in the {impl} run: {', '.join(f'{k[0]}@{k[1]}' for k in result[f'only_{impl}'])})")
  return lines


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("jax_json", help="run.py --json of the JAX run (--impl jax, the default)")
  p.add_argument("warp_json", help="run.py --json of the Warp run (--impl warp), same machine and options")
  p.add_argument("--json", default=None, help="also write the ratios here")
  a = p.parse_args(argv)
  try:
    result = compare(merge_peers.load_run(a.jax_json), merge_peers.load_run(a.warp_json))
  except ValueError as e:
    p.error(str(e))
  print("\n".join(table(result)))
  if a.json:
    merge_peers.write_json(a.json, result)
  return 0


if __name__ == "__main__":
  sys.exit(main())
