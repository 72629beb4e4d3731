"""The end of a training run: its exported policy on the paper's two scenarios, as the user reads it.

    result = run(policy_dir, out)   # seed-sim and seed-onset, faulty and healthy robot, 10 s each;
                                    # writes out/final_eval.json atomically and prints the table
    is_gait(result, target_speed)   # no fall and mean speed within 20 % of the target, every robot

`train.py` calls `run` after every run that was not interrupted (`--final-eval 0` skips it). The
rollouts are `evaluation.run_scenario`'s (MJX, exact home pose, by default); the rule is the gait
eval's (`gait_eval.py`) on one start per scenario.
"""
from __future__ import annotations

import os
from typing import Any, Dict, List

from mjx_quad.evaluate.gait import SPEED_TOL  # the gait eval's success: speed within +-20 % of the target

SCENARIOS = ("seed-sim", "seed-onset")
ROBOTS = ("faulty", "healthy")


def is_gait(result: Dict[str, Dict[str, Dict[str, Any]]], target_speed: float) -> bool:
  """Every robot of every scenario in `result` stayed up and kept its mean forward speed within
  SPEED_TOL (a fraction) of `target_speed`."""
  return all(not r["fell"] and abs(r["mean_speed_mps"] - target_speed) <= SPEED_TOL * target_speed
             for robots in result.values() for r in robots.values())


def table(result: Dict[str, Dict[str, Dict[str, Any]]]) -> List[str]:
  """One line per (scenario, robot): fell or walks, speed, distance, drift; the faulty robot's
  max |dx| / |dy| from the healthy one's COM path."""
  rows = []
  for name, robots in result.items():
    for kind, r in robots.items():
      rows.append(f"  {name:<10} {kind:<7} {'FELL at %.2fs' % r['time_to_fall_s'] if r['fell'] else 'walks':<14} "
                  f"{r['mean_speed_mps']:+.3f} m/s  {r['distance_m']:.2f} m  drift {r['lateral_drift_mm']:.0f} mm"
                  + (f"  |dx| {r['max_dx_mm']:.0f} mm |dy| {r['max_dy_mm']:.0f} mm" if kind == "faulty" else ""))
  return rows


def run(policy_dir: str, out: str, quiet: bool = False, backend: str = "mjx") -> Dict[str, Any]:
  """Evaluates the policy in `policy_dir` on SCENARIOS, writes `out`/final_eval.json and (unless
  `quiet`) prints the table, the verdict and the `eval.py` command to look closer. Returns the
  JSON's dict: {scenario: {"faulty": metrics, "healthy": metrics}}."""
  from mjx_quad import evaluate as ev
  from mjx_quad.train import run_dir
  lp = ev.load(policy_dir)
  result: Dict[str, Any] = {}
  for name in SCENARIOS:
    m = ev.run_scenario(lp, ev.SCENARIOS[name], backend=backend)["metrics"]
    result[name] = {kind: m[kind] for kind in ROBOTS}
  os.makedirs(out, exist_ok=True)
  run_dir.atomic_json(os.path.join(out, "final_eval.json"), result)
  if not quiet:
    target = lp.env_config.target_speed
    print(f"exported policy {policy_dir} (target speed {target:g} m/s; dx/dy = faulty vs healthy COM path):")
    print("\n".join(table(result)))
    print("  => " + (f"a working gait: no fall, speed within {SPEED_TOL * 100:g} % of the target, healthy and faulty"
                     if is_gait(result, target) else
                     "NOT a working gait yet (fell or off the target speed): train longer (--max-time) or see README"))
    print(f"  look closer: python eval.py --policy {policy_dir} --scenario seed-sim "
          f"--out {os.path.join(out, 'eval', 'seed-sim')}")
  return result
