"""Fault detector benchmark: accuracy, delay and false alarms of `mjx_quad.detect.detector` on rollouts.

A thin CLI over `mjx_quad.detect.measure` (which `eval.py --detect` uses too). Rollouts are native
MuJoCo (`evaluation.rollout_native`, CPU; `--backend mjx`: one batched MJX rollout, for a GPU) of a
shipped policy: every single-joint fault (12 joints x free/locked) with its onset drawn uniformly
in [0.5, 5] s, 6 s each, and healthy 10 s episodes. The detector sees only what a robot computer
has: the action, the measured joint angles and velocities, and policy.json's action mapping.

Metrics
  correct@200ms   the first detection of the episode names the failed joint and its kind, and comes
                  at t_detect in [onset, onset + 0.2 s] (a detection before the onset is a false alarm
                  and counts as a miss)
  delay           t_detect - onset of the correct detections (the onset itself lies between two
                  control samples, so 0 < delay; the first sample after onset is at most 25 ms later)
  false alarms    detections on healthy robots (healthy episodes, and fault episodes before their
                  onset), per robot-hour of healthy walking while the robot is up (samples after a
                  fall are not counted as walking)

    python benchmarks/detector.py                       # generate (cached) + evaluate, ~8 min on 2 cores
    python benchmarks/detector.py --episodes 4 --healthy 16 --json /tmp/det.json   # small
    python benchmarks/detector.py --backend mjx        # on a GPU (cache *_mjx.npz)

Measured numbers: docs/detector.md.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Dict

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mjx_quad.detect import measure as detect_eval  # noqa: E402
from mjx_quad.detect.measure import conditions, evaluate, table  # noqa: E402,F401


def generate(policy: str, seed: int, episodes: int, healthy: int, cache: str, backend: str = "mujoco",
             fault_s: float = 6.0, healthy_s: float = 10.0, batch: int = 48) -> Dict[str, np.ndarray]:
  """`detect_eval.generate` of the policy, cached in `cache` (an .npz) when given. The cache records
  what it holds (policy, seed, episodes, healthy, backend, durations); a cache of anything else is
  refused with an error naming it, never silently used."""
  key = json.dumps(dict(policy=os.path.abspath(policy), seed=seed, episodes=episodes, healthy=healthy,
                        backend=backend, fault_s=fault_s, healthy_s=healthy_s), sort_keys=True)
  if cache and os.path.exists(cache):
    with np.load(cache, allow_pickle=False) as d:
      got = str(d["cache_key"]) if "cache_key" in d.files else "(no record: an old cache)"
      if got != key:
        raise SystemExit(f"error: cache {cache} holds other rollouts: {got}; wanted {key}; delete it or give --cache")
      return {k: d[k] for k in d.files if k != "cache_key"}
  from mjx_quad import evaluate as ev
  res = detect_eval.generate(ev.load(policy), conditions(seed, episodes), healthy, seed=seed, backend=backend,
                             fault_s=fault_s, healthy_s=healthy_s, batch=batch,
                             log=lambda m: print(m, file=sys.stderr, flush=True))
  if cache:
    os.makedirs(os.path.dirname(os.path.abspath(cache)), exist_ok=True)
    tmp = cache + ".tmp.npz"
    np.savez_compressed(tmp, cache_key=np.array(key), **res)
    os.replace(tmp, cache)
  return res


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--policy", default="policies/random_faults")
  p.add_argument("--seed", type=int, default=2, help="rollout seed (1 was used to tune thresholds)")
  p.add_argument("--episodes", type=int, default=10, help="episodes per fault condition (24 conditions)")
  p.add_argument("--healthy", type=int, default=360, help="healthy 10 s episodes (360 = 1 robot-hour)")
  p.add_argument("--backend", default="mujoco", choices=("mujoco", "mjx"),
                 help="mujoco: native, CPU (the measured numbers); mjx: one batched rollout (GPU) [mujoco]")
  p.add_argument("--cache", default=None, help="npz cache of the rollouts (default /tmp/mjx_quad_detector_*.npz)")
  p.add_argument("--json", default="out/detector.json")
  a = p.parse_args(argv)
  cache = a.cache or (f"/tmp/mjx_quad_detector_{os.path.basename(os.path.normpath(a.policy))}"
                      f"_s{a.seed}_e{a.episodes}_h{a.healthy}{'_mjx' if a.backend == 'mjx' else ''}.npz")
  t0 = time.time()
  data = generate(a.policy, a.seed, a.episodes, a.healthy, cache, a.backend)
  gen_s = time.time() - t0
  with open(os.path.join(a.policy, "policy.json")) as f:
    meta = json.load(f)
  t0 = time.time()
  res = evaluate(data, meta)
  res.update(policy=a.policy, seed=a.seed, generate_s=gen_s, evaluate_s=time.time() - t0,
             backend="mujoco (native, CPU)" if a.backend == "mujoco" else "mjx (batched)")
  print(table(res))
  if a.json:
    os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
    with open(a.json, "w") as f:
      json.dump(res, f, indent=1)
    print(f"wrote {a.json}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
