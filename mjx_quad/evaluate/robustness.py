"""The robustness suite: named perturbations x fault cases -> no-fall rate and forward speed.

A variant is data: a `perturb.Perturbation` (a DRConfig, fixed where lo == hi, plus the native-only
floor / solver switches and the push window), so another harness can rebuild it from its JSON
(`Perturbation.from_dict`). `VARIANTS` are the named ones; `parse_variants` also takes ad-hoc ones,
'FIELD=V[..HI][+FIELD=...]' over DRConfig's fields, floor, solver and push_window_s.

Cases (`case_specs`): healthy + the 24 single faults (12 joints x free / locked) at onset 0 s and
at a mid-gait onset, uniform in [lo, hi] (1..5 s) per start and shared by every case and variant
of that start. N episodes are N different starts (start keys from the seed; the start noise is the
policy's training init_noise unless given): every variant sees the same starts. One batch of
49 * N robots per variant, on 'mujoco' (native, CPU, float64) or 'mjx' (the fixed DRConfig in the
env; native-only variants are skipped there).
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from mjx_quad.config import DRConfig
from mjx_quad.evaluate import perturb
from mjx_quad.evaluate.metrics import episode_metrics
from mjx_quad.evaluate.perturb import Perturbation
from mjx_quad.evaluate.rollout_mjx import LoadedPolicy
from mjx_quad.evaluate.scenarios import (EvalError, check_onset, matrix_onsets, matrix_specs,
                                         onset_range, rollout, stack_faults, start_keys, steps_for)

DEFAULT_MID_ONSET_S = (1.0, 5.0)
ONE_KICK_INTERVAL_S = 1e3  # after the one kick, the next is due 1000 s later: never in an episode


@dataclasses.dataclass(frozen=True)
class Variant:
  name: str
  perturbation: Perturbation
  text: str  # what it is, in words (the exact definition is the perturbation's data)


def _fixed(**kw) -> DRConfig:
  return DRConfig(**{k: (v, v) if k not in ("noise_level", "com_offset") else v for k, v in kw.items()})


def _push(speed: float) -> Perturbation:
  return Perturbation(dr=DRConfig(push_speed=(speed, speed),
                                  push_interval_s=(ONE_KICK_INTERVAL_S, ONE_KICK_INTERVAL_S)),
                      push_window_s=DEFAULT_MID_ONSET_S)


_V = [
    ("nominal", Perturbation(), "the policy's own physics, no perturbation"),
    ("latency_25ms", Perturbation(dr=_fixed(latency_s=0.025)),
     "each action acts 25 ms (round(0.025 / dt) physics steps) after its control step begins"),
    ("latency_50ms", Perturbation(dr=_fixed(latency_s=0.05)), "the same, 50 ms"),
    ("motor_x0.7", Perturbation(dr=_fixed(motor_strength=0.7)),
     "every joint's motor torque, and so its limit, x 0.7: tau = 0.7 * clip(PD, +-limit)"),
    ("motor_x0.6", Perturbation(dr=_fixed(motor_strength=0.6)), "the same, x 0.6"),
    ("motor_x0.5", Perturbation(dr=_fixed(motor_strength=0.5)), "the same, x 0.5"),
    ("friction_0.3", Perturbation(dr=_fixed(friction=0.3)),
     "every geom's sliding friction x 0.3 (foot-floor contact 1.0 -> 0.3 on our robot)"),
    ("friction_1.2", Perturbation(dr=_fixed(friction=1.2)), "the same, x 1.2"),
    ("mass_x1.3", Perturbation(dr=_fixed(mass_scale=1.3)), "every body's mass and inertia x 1.3"),
    ("push_1.0mps", _push(1.0), "one horizontal torso velocity kick of 1.0 m/s, direction uniform, "
     "at a time uniform in 1-5 s (the first control step from then on)"),
    ("push_1.5mps", _push(1.5), "the same, 1.5 m/s"),
    ("sensor_noise", Perturbation(dr=_fixed(noise_level=1.0)),
     "uniform noise on the measured values, +-(joint pos 0.03 rad, joint vel 1.5 rad/s, gyro 0.2 "
     "rad/s, gravity 0.05, body velocity 0.1 m/s), fresh every control step"),
    ("rough_floor", Perturbation(floor="rough"),
     "random domes 0-2 cm high, 0.2 m apart, on the plane floor (perturb.ROUGH_FLOOR)"),
    ("accurate_solver", Perturbation(solver="accurate"),
     "implicitfast integrator and 100 solver iterations instead of the model's (Euler, 4)"),
]
VARIANTS: Dict[str, Variant] = {n: Variant(n, p, t) for n, p, t in _V}
_SWITCHES = ("floor", "solver", "push_window_s", "gyro_bias")


def _num(s: str, what: str) -> float:
  try:
    v = float(s)
  except ValueError:
    raise EvalError(f"variant {what}: {s!r} is not a number") from None
  if not math.isfinite(v):
    raise EvalError(f"variant {what}: {s!r} is not finite")
  return v


def parse_variant(item: str) -> Variant:
  """A named variant, or 'FIELD=V[..HI][+FIELD=...]' (one-line EvalError when malformed)."""
  if item in VARIANTS:
    return VARIANTS[item]
  if "=" not in item:
    raise EvalError(f"unknown robustness variant {item!r}; known: {', '.join(VARIANTS)} "
                    f"(or FIELD=VALUE[+FIELD=VALUE], FIELD a DRConfig field, floor, solver, push_window_s or gyro_bias)")
  dr_fields = {f.name: f for f in dataclasses.fields(DRConfig)}
  dr, sw = {}, {}
  for part in item.split("+"):
    field, _, value = part.partition("=")
    what = f"{item!r} ({field}={value})"
    if field in ("floor", "solver"):
      sw[field] = value
    elif field == "gyro_bias":
      sw[field] = _num(value, what)
    elif field == "push_window_s" or field in dr_fields:
      nums = [_num(x, what) for x in value.split("..")]
      if len(nums) not in (1, 2):
        raise EvalError(f"variant {what}: give a value or a range LO..HI")
      scalar = field in dr_fields and not isinstance(dr_fields[field].default, tuple)
      if scalar and len(nums) != 1:
        raise EvalError(f"variant {what}: {field} takes one value")
      v = nums[0] if scalar else (nums[0], nums[-1])
      (sw if field == "push_window_s" else dr)[field] = v
    else:
      raise EvalError(f"variant {what}: unknown field {field!r}; known: {', '.join(dr_fields)}, "
                      f"{', '.join(_SWITCHES)}")
  try:
    p = Perturbation(dr=DRConfig(**dr), **sw)
  except ValueError as e:
    raise EvalError(f"variant {item!r}: {e}") from None
  return Variant(item, p, "ad hoc: " + item)


def parse_variants(text: Optional[str]) -> List[Variant]:
  """'all' (or None) -> every named variant; else a comma-separated list, each `parse_variant`."""
  if text is None or text.strip() == "all":
    return list(VARIANTS.values())
  items = [x.strip() for x in text.split(",")]
  if not all(items):
    raise EvalError(f"robustness variants {text!r}: an empty name in the list")
  out = [parse_variant(x) for x in items]
  dup = sorted({v.name for v in out if [w.name for w in out].count(v.name) > 1})
  if dup:
    raise EvalError(f"robustness variants {text!r}: {', '.join(dup)} given twice")
  return out


def definition(v: Variant) -> str:
  """The exact definition: every DRConfig field off nominal, and the switches off default."""
  d, nominal = v.perturbation.to_dict(), Perturbation().to_dict()
  parts = [f"{k}={tuple(x) if isinstance(x, list) else x}" for k, x in d["dr"].items() if x != nominal["dr"][k]]
  parts += [f"{k}={tuple(d[k]) if isinstance(d[k], list) else d[k]}" for k in _SWITCHES if d[k] != nominal[k]]
  return ", ".join(parts) or "DRConfig() (nominal)"


def variant_table(variants: Sequence[Variant]) -> str:
  w = max(len(v.name) for v in variants)
  lines = [f"{'variant':{w}s}  definition (DRConfig fields / native switches)  -- meaning"]
  lines += [f"{v.name:{w}s}  {definition(v)}  -- {v.text}" for v in variants]
  return "\n".join(lines)


def case_specs(mid_onset_s, only: Optional[Sequence[str]] = None) -> List[str]:
  """healthy + the 24 single faults at onset 0 + the same at the mid-gait onset (49 cases); with
  `only` (JOINT:KIND names, e.g. a specialist's own fault), healthy + those faults at both onsets."""
  first, mid = matrix_specs(0.0), matrix_specs(mid_onset_s)
  if only is not None:
    unknown = [c for c in only if c not in first[1:]]
    if unknown or not only:
      raise EvalError(f"robustness cases must be single faults JOINT:KIND without an onset (e.g. "
                      f"FR_knee:free), got {', '.join(unknown) or repr(only)}")
    keep = [i for i, c in enumerate(first) if i == 0 or c in only]
    first, mid = [first[i] for i in keep], [mid[i] for i in keep]
  return first + mid[1:]


def case_faults(mid_onset_s, seed: int, episodes: int, only: Optional[Sequence[str]] = None):
  """The batched FaultState of every case x episode (case-major) and the episodes' mid onsets."""
  from mjx_quad.sim import faults
  specs = case_specs(mid_onset_s, only)
  mid = matrix_onsets(mid_onset_s, seed, episodes)
  one = {s: faults.parse(s.split("@")[0]) for s in specs}
  fault = stack_faults([one[s] for s in specs for _ in range(episodes)])
  on = np.asarray(fault.onset_s)
  late = (np.arange(len(specs) * episodes) >= (len(specs) + 1) // 2 * episodes)[:, None]
  at = np.where(late, np.tile(mid, len(specs))[:, None], on)
  return fault.replace(onset_s=np.where(np.isfinite(on), at, on).astype(np.float32)), mid


def cell(eps: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
  fell = np.array([e["fell"] for e in eps], bool)
  v = np.array([e["mean_speed_mps"] for e in eps], np.float64)
  return {"no_fall": float(1.0 - fell.mean()), "mean_speed_mps": float(v.mean()),
          "speed_min_max": [float(v.min()), float(v.max())], "fell": fell.tolist()}


def summarize_variant(cells: Dict[str, Dict[str, Any]], target_speed: float) -> Dict[str, Any]:
  """Overall no-fall rate (every case x episode), the worst case, speeds."""
  fell = np.concatenate([c["fell"] for c in cells.values()])
  worst = min(cells, key=lambda k: (cells[k]["no_fall"], cells[k]["mean_speed_mps"]))
  v_h = cells["none"]["mean_speed_mps"]
  return {"overall_no_fall": float(1.0 - fell.mean()), "worst_case": worst,
          "worst_no_fall": cells[worst]["no_fall"],
          "mean_speed_mps": float(np.mean([c["mean_speed_mps"] for c in cells.values()])),
          "healthy_speed_mps": v_h,
          "healthy_speed_rel_target": v_h / target_speed if target_speed else None}


def run_suite(lp: LoadedPolicy, variants: Sequence[Variant], *, episodes: int = 4, seed: int = 0,
              backend: str = "mujoco", duration_s: Optional[float] = None,
              init_noise: Optional[float] = None, mid_onset_s=DEFAULT_MID_ONSET_S,
              only: Optional[Sequence[str]] = None,
              say: Callable[[str], None] = lambda m: None) -> Dict[str, Any]:
  """Every variant x case over the same `episodes` starts; the robustness.json dict. `only`: the
  faults (JOINT:KIND) whose cases run beside healthy (default: all 24)."""
  if episodes < 1:
    raise EvalError(f"--episodes must be >= 1, got {episodes!r}")
  steps = steps_for(lp, duration_s)
  dt, dur = lp.control_dt, steps * lp.control_dt
  check_onset(mid_onset_s, dur, f"the mid-gait onset {mid_onset_s!r} s of --robustness",
              "; give an earlier --onset or a longer --duration")
  specs = case_specs(mid_onset_s, only)
  fault, mid = case_faults(mid_onset_s, seed, episodes, only)
  E = episodes
  keys = np.tile(start_keys(seed, E), (len(specs), 1))
  noise = lp.env_config.init_noise if init_noise is None else float(init_noise)
  results, skipped = {}, {}
  for v in variants:
    p = v.perturbation
    if backend == "mjx" and p.native_only:
      skipped[v.name] = f"MJX cannot run {' or '.join(p.native_only)}: native MuJoCo only"
      say(f"robustness: {v.name} skipped on mjx ({skipped[v.name]})")
      continue
    if p.push_window_s is not None and p.push_window_s[0] >= dur:
      say(f"robustness: {v.name}: its kick window starts at {p.push_window_s[0]:g} s, after the "
          f"{dur:g} s episode: no kick")
    t0 = time.time()
    try:
      traj = rollout(lp, keys, fault, steps, backend, noise, p)
    except ValueError as e:  # a world this variant cannot build (one line): the others still run
      skipped[v.name] = str(e).splitlines()[0]
      say(f"robustness: {v.name} skipped ({skipped[v.name]})")
      continue
    cells = {spec: cell([episode_metrics(traj, c * E + e, None, dt) for e in range(E)])
             for c, spec in enumerate(specs)}
    r = summarize_variant(cells, lp.env_config.target_speed)
    r.update(definition=definition(v), text=v.text, perturbation=p.to_dict(), cases=cells,
             rollout_s=time.time() - t0)
    results[v.name] = r
    say(f"robustness: {v.name:16s} no fall {r['overall_no_fall']:6.1%}, worst {r['worst_case']} "
        f"{r['worst_no_fall']:.0%}, healthy v {r['healthy_speed_mps']:.3f} m/s ({r['rollout_s']:.1f} s)")
  return {
      "policy": os.path.abspath(lp.path), "policy_fault": lp.meta.get("fault"), "backend": backend,
      "episodes": E, "seed": seed, "init_noise": noise, "steps": steps, "control_dt": dt,
      "duration_s": dur, "mid_onset_s": list(onset_range(mid_onset_s)), "mid_onsets_s": mid.tolist(),
      "target_speed_mps": lp.env_config.target_speed, "cases": specs, "variants": results,
      "skipped": skipped, "rough_floor": perturb.ROUGH_FLOOR, "accurate_solver": perturb.ACCURATE_SOLVER,
      "definitions": {
          "no_fall": "share of the case's episodes (starts) without a fall over the whole duration",
          "mean_speed_mps": "mean over episodes of (x(t_end) - x(0)) / t_end of the COM, t_end the "
                            "fall or the end",
          "overall_no_fall": "share of all case x episode runs of the variant without a fall",
          "worst_case": "the case with the lowest no-fall rate (ties: the slowest)",
          "healthy_speed_rel_target": "the healthy case's mean speed / the policy's target speed",
          "cases": "'none' = healthy; JOINT:KIND = that fault from t = 0; JOINT:KIND@LO..HI = from "
                   "the start's mid-gait onset (mid_onsets_s, one per episode, shared by all cases)",
      },
  }


def table(m: Dict[str, Any]) -> str:
  """Per variant: overall no-fall, worst case, speeds; then case x variant no-fall rates (%)."""
  V = m["variants"]
  lines = [f"robustness ({m['backend']}, {m['episodes']} starts per cell, {m['duration_s']:g} s, init "
           f"noise {m['init_noise']:g} rad, mid-gait onset {m['mid_onset_s'][0]:g}..{m['mid_onset_s'][1]:g} s)",
           f"{'variant':16s} {'no fall':>7s} {'worst case':>28s} {'v mean':>7s} {'v heal':>7s} {'v/v_tgt':>7s}"]
  lines.append("-" * len(lines[-1]))
  for n, r in V.items():
    rel = r["healthy_speed_rel_target"]
    lines.append(f"{n:16s} {r['overall_no_fall']:7.1%} {r['worst_case']:>22s} {r['worst_no_fall']:5.0%} "
                 f"{r['mean_speed_mps']:7.3f} {r['healthy_speed_mps']:7.3f} {'-' if rel is None else format(rel, '.2f'):>7s}")
  for n, why in m["skipped"].items():
    lines.append(f"{n:16s} skipped: {why}")
  if not V:
    return "\n".join(lines)
  names = list(V)
  for key, head, fmt in (("no_fall", "no-fall rate (%)", lambda x: f"{100 * x:.0f}"),
                         ("mean_speed_mps", "mean forward speed (m/s)", lambda x: f"{x:.2f}")):
    lines += ["", f"{head}, case x variant: " + "  ".join(f"[{i}] {n}" for i, n in enumerate(names)),
              f"{'case':22s} " + " ".join(f"{'[' + str(i) + ']':>5s}" for i in range(len(names)))]
    for c in m["cases"]:
      lines.append(f"{c:22s} " + " ".join(f"{fmt(V[n]['cases'][c][key]):>5s}" for n in names))
  return "\n".join(lines)
