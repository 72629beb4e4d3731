"""Scenarios and the fault-tolerance matrix: faulty vs healthy robots from the same starts in one
batch on either backend (`rollout`: 'mjx' or 'mujoco'), their metrics.json dicts and text tables.

* `run_scenario`: one fault spec (`SCENARIOS` names the seed paper's) vs the healthy robot.
* `run_matrix`: 'none' + every single-joint fault (`matrix_specs`), each over the same starts.
"""
from __future__ import annotations

import json
import math
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from mjx_quad.sim import robot
from mjx_quad.config import EnvConfig
from mjx_quad.evaluate.metrics import COM_SOURCE, METRIC_KEYS, episode_metrics, summarize
from mjx_quad.evaluate.rollout_mjx import LoadedPolicy, rollout_mjx
from mjx_quad.evaluate.rollout_native import rollout_native

# The seed paper's scenarios (each a named fault spec).
SCENARIOS = {
    "seed-sim": "FR_knee:free",        # right-front knee swings free from the start
    "seed-onset": "FR_knee:free@0.2",  # walks healthy, the FR knee fails at 0.2 s
    "healthy": "none",
}
# The seed's COM deviation claims (faulty vs healthy COM path), for reference in reports.
SEED_TARGETS_MM = {"max_dx_mm": 8.0, "max_dy_mm": 5.0}
MIN_SPEED_MPS = 0.01  # a healthy robot slower than this stands: no speed ratio against it


class EvalError(ValueError):
  """Bad evaluation input (unknown scenario, bad option value)."""


# ============================================================================ scenario -> faults
def resolve_fault(spec: str, n: int, seed: int, cfg: EnvConfig):
  """A spec -> a batched FaultState of n robots (a distribution spec is sampled per robot)."""
  import jax
  from mjx_quad.sim import faults
  fs = faults.parse_spec(spec)
  if fs.deterministic:
    one = faults.parse(spec)
    return jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], n, 0), one)
  keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), 7919), n)
  return jax.device_get(jax.jit(jax.vmap(lambda k: faults.sample(fs, cfg.fault_sampler, k)))(keys))


def stack_faults(items: Sequence[Any]):
  """A list of FaultState (unbatched) -> one batched FaultState (numpy)."""
  import jax
  return jax.tree.map(lambda *x: np.stack([np.asarray(v) for v in x]), *items)


def concat_faults(a, b):
  import jax
  return jax.tree.map(lambda x, y: np.concatenate([np.asarray(x), np.asarray(y)]), a, b)


def start_keys(seed: int, n: int) -> np.ndarray:
  import jax
  return np.asarray(jax.random.split(jax.random.PRNGKey(seed), n))


def rollout(lp: LoadedPolicy, keys, fault, steps: int, backend: str = "mjx",
            init_noise: Optional[float] = None, perturbation=None) -> Dict[str, np.ndarray]:
  """One batch on either backend; perturbation: a `perturb.Perturbation` (None: nominal physics)."""
  if backend == "mjx":
    return rollout_mjx(lp, keys, fault, steps, init_noise, perturbation)
  if backend == "mujoco":
    return rollout_native(lp, keys, fault, steps, init_noise, perturbation=perturbation)
  raise EvalError(f"unknown backend {backend!r}; expected 'mjx' or 'mujoco'")


# ============================================================================ experiments
def steps_for(lp: LoadedPolicy, duration_s: Optional[float]) -> int:
  dur = lp.env_config.episode_s if duration_s is None else float(duration_s)
  steps = int(round(dur / lp.control_dt))
  if steps < 1 or not math.isfinite(dur):
    raise EvalError(f"duration must be at least one control step ({lp.control_dt} s), got {duration_s!r}")
  return steps


def first_onset(fault_b) -> Tuple[List[int], Optional[float]]:
  """(failed joint indices, earliest onset in s) of one robot's (numpy) FaultState."""
  failed = np.flatnonzero(np.asarray(fault_b.free) | np.asarray(fault_b.locked)).tolist()
  on = np.asarray(fault_b.onset_s)[failed]
  return failed, (round(float(on.min()), 6) if len(failed) else None)  # float32 0.2 -> 0.2


def run_scenario(lp: LoadedPolicy, spec: str, *, episodes: int = 1, seed: int = 0,
                 backend: str = "mjx", duration_s: Optional[float] = None,
                 init_noise: float = 0.0) -> Dict[str, Any]:
  """Faulty (spec) vs healthy robot from the same starts: E faulty + E healthy robots, one batch.

  Returns {"metrics": metrics.json dict, "traj": trajectory batch (faulty 0..E-1, healthy E..2E-1),
           "fault": batched FaultState}.
  """
  from mjx_quad.sim import faults
  if episodes < 1:
    raise EvalError(f"--episodes must be >= 1, got {episodes!r}")
  faults.parse_spec(spec)
  steps = steps_for(lp, duration_s)
  keys = start_keys(seed, episodes)
  f_faulty = resolve_fault(spec, episodes, seed, lp.env_config)
  f_healthy = resolve_fault("none", episodes, seed, lp.env_config)
  fault = concat_faults(f_faulty, f_healthy)
  traj = rollout(lp, np.concatenate([keys, keys]), fault, steps, backend, init_noise)
  dt = lp.control_dt
  E = episodes
  faulty = [episode_metrics(traj, e, E + e, dt) for e in range(E)]
  healthy = [episode_metrics(traj, E + e, None, dt) for e in range(E)]
  ep0 = type(f_faulty)(**{k: np.asarray(getattr(f_faulty, k))[0] for k in ("free", "locked", "onset_s", "lock_angle")})
  failed, onset = first_onset(ep0)
  metrics = {
      "fault": spec, "fault_episode0": faults.describe(ep0), "backend": backend,
      "policy": os.path.abspath(lp.path), "policy_fault": lp.meta.get("fault"),
      "episodes": E, "seed": seed, "init_noise": init_noise, "steps": steps,
      "control_dt": dt, "duration_s": steps * dt,
      "failed_joints": [robot.JOINT_NAMES[j] for j in failed], "onset_s": onset,
      "com_source": COM_SOURCE,
      "deviation_definition": "faulty vs healthy robot, same start (key), command and duration; "
                              "max over t while both are up",
      "faulty": {k: faulty[0][k] for k in METRIC_KEYS},
      "healthy": {k: healthy[0][k] for k in METRIC_KEYS},
      "summary": {"faulty": summarize(faulty), "healthy": summarize(healthy)},
      "per_episode": {"faulty": faulty, "healthy": healthy},
      "seed_targets_mm": SEED_TARGETS_MM,
  }
  return {"metrics": metrics, "traj": traj, "fault": fault, "failed": failed, "onset": onset}


def onset_range(onset_s) -> Tuple[float, float]:
  """A matrix onset: one time in s, or a (lo, hi) range the episodes' onsets are drawn from."""
  lo, hi = (onset_s, onset_s) if np.isscalar(onset_s) else (float(onset_s[0]), float(onset_s[1]))
  if not (0 <= lo <= hi < np.inf):
    raise EvalError(f"matrix onset must be a time >= 0 or a range 0 <= lo <= hi, got {onset_s!r}")
  return float(lo), float(hi)


def check_onset(onset_s, episode_s: float, what: str, hint: str = "") -> None:
  """EvalError unless every onset of `onset_s` (a time or a (lo, hi) range) comes before the end
  of the episode_s-long episode; `what` names the onset in the message."""
  if onset_range(onset_s)[1] >= episode_s:
    raise EvalError(f"{what} must come before the end of the {episode_s:g} s episode{hint}")


def matrix_specs(onset_s=0.0) -> List[str]:
  """'none' + every single-joint fault (12 joints x free/locked), onset at onset_s (or 'lo..hi')."""
  from mjx_quad.sim import faults
  lo, hi = onset_range(onset_s)
  suffix = f"@{lo:g}..{hi:g}" if hi > lo else (f"@{lo:g}" if lo > 0 else "")
  return ["none"] + [f"{j}:{k}{suffix}" for j in robot.JOINT_NAMES for k in faults.KINDS]


def matrix_onsets(onset_s, seed: int, episodes: int) -> np.ndarray:
  """The onset of each episode index: fixed, or drawn uniformly in [lo, hi] from `seed`; episode e
  has the same onset in every condition (paired comparison)."""
  lo, hi = onset_range(onset_s)
  u = np.random.default_rng([seed, 0x0e5e7]).random(episodes) if hi > lo else np.zeros(episodes)
  return (lo + (hi - lo) * u).astype(np.float32)


def run_matrix(lp: LoadedPolicy, *, episodes: int = 32, seed: int = 0, backend: str = "mjx",
               duration_s: Optional[float] = None, init_noise: Optional[float] = None,
               onset_s=0.0) -> Dict[str, Any]:
  """Every single-joint fault and healthy, each over the same `episodes` random starts, in ONE batch.

  onset_s: the faults' onset in s, or a (lo, hi) range: episode e's onset is drawn once and shared
  by all conditions."""
  from mjx_quad.sim import faults
  if episodes < 1:
    raise EvalError(f"--episodes must be >= 1, got {episodes!r}")
  specs = matrix_specs(onset_s)
  S, E = len(specs), episodes
  steps = steps_for(lp, duration_s)
  check_onset(onset_s, steps * lp.control_dt, f"matrix onset {onset_s!r} s")
  keys = start_keys(seed, E)
  onsets = matrix_onsets(onset_s, seed, E)
  fault = stack_faults([faults.parse(s.split("@")[0]) for s in specs for _ in range(E)])
  on = np.asarray(fault.onset_s)
  fault = fault.replace(onset_s=np.where(np.isfinite(on), np.tile(onsets, S)[:, None], on).astype(np.float32))
  traj = rollout(lp, np.tile(keys, (S, 1)), fault, steps, backend, init_noise)
  dt = lp.control_dt
  rows = {}
  for s, spec in enumerate(specs):
    eps = [episode_metrics(traj, s * E + e, None if s == 0 else e, dt) for e in range(E)]
    rows[spec] = summarize(eps)
  v_h = rows["none"]["mean_speed_mps"]
  for spec, r in rows.items():
    r["speed_rel_healthy"] = (r["mean_speed_mps"] / v_h) if abs(v_h) >= MIN_SPEED_MPS else None
  table = {j: {k: rows[[s for s in specs if s.startswith(f"{j}:{k}")][0]] for k in faults.KINDS}
           for j in robot.JOINT_NAMES}
  noise = lp.env_config.init_noise if init_noise is None else init_noise
  return {
      "metrics": {
          "policy": os.path.abspath(lp.path), "policy_fault": lp.meta.get("fault"), "backend": backend,
          "episodes": E, "seed": seed, "init_noise": noise, "onset_s": list(onset_range(onset_s)) if np.ndim(onset_s) else onset_s,
          "onsets_s": onsets.tolist(), "steps": steps,
          "control_dt": dt, "duration_s": steps * dt, "com_source": COM_SOURCE,
          "definitions": {
              "success_rate": "share of episodes without a fall over the whole duration",
              "speed_rel_healthy": "mean speed (distance / time up) over episodes, divided by the "
                                   "healthy robot's (null if the healthy robot does not walk, |v| < 1 cm/s)",
              "mean_lateral_drift_mm": "mean over episodes of max_t |y(t) - y(0)|",
              "mean_max_dy_mm": "mean over episodes of max_t |y_f(t) - y_h(t)|, healthy robot of the same start",
          },
          "healthy": rows["none"],
          "matrix": table,
          "scenarios": specs,
      },
      "traj": traj,
  }


# ============================================================================ reports
def _fmt(v, spec=".1f"):
  if v is None:
    return "-"
  if isinstance(v, bool):
    return "yes" if v else "no"
  return format(v, spec)


def scenario_table(metrics: Dict[str, Any]) -> str:
  head = (f"{'run':8s} {'fell':>4s} {'t_fall s':>8s} {'dist m':>7s} {'v m/s':>7s} {'drift mm':>8s} "
          f"{'max|dx| mm':>10s} {'max|dy| mm':>10s}")
  f0 = metrics.get("fault_episode0", metrics["fault"])
  drawn = "" if f0 == metrics["fault"] else f", drawn {f0}"
  lines = [f"fault {metrics['fault']} ({metrics['backend']}, {metrics['duration_s']:g} s, "
           f"episode 0 of {metrics['episodes']}{drawn})", head, "-" * len(head)]
  for name in ("faulty", "healthy"):
    r = metrics[name]
    lines.append(f"{name:8s} {_fmt(r['fell']):>4s} {_fmt(r['time_to_fall_s'], '.2f'):>8s} "
                 f"{r['distance_m']:7.3f} {r['mean_speed_mps']:7.3f} {r['lateral_drift_mm']:8.1f} "
                 f"{r['max_dx_mm']:10.1f} {r['max_dy_mm']:10.1f}")
  if metrics["episodes"] > 1:
    s = metrics["summary"]
    lines.append(f"over {metrics['episodes']} episodes: success faulty {s['faulty']['success_rate']:.0%}, "
                 f"healthy {s['healthy']['success_rate']:.0%}; mean max|dx| {s['faulty']['mean_max_dx_mm']:.1f} mm, "
                 f"mean max|dy| {s['faulty']['mean_max_dy_mm']:.1f} mm")
    lines.append(spread_line(metrics["per_episode"]["faulty"], metrics.get("init_noise")))
  return "\n".join(lines)


def spread_line(eps: Sequence[Dict[str, Any]], init_noise: Optional[float] = None) -> str:
  """The faulty runs' spread over their starts: min / median / max of speed, max|dx|, max|dy|."""
  def mmm(k, scale, spec):
    v = np.array([e[k] for e in eps], np.float64) * scale
    return "/".join(format(x, spec) for x in (v.min(), np.median(v), v.max()))
  noise = "" if init_noise is None else f" (init noise {init_noise:g} rad)"
  same = all(e == eps[0] for e in eps[1:])
  return (f"spread over the {len(eps)} starts{noise}, min/median/max: v {mmm('mean_speed_mps', 1, '.3f')} m/s, "
          f"max|dx| {mmm('max_dx_mm', 1, '.1f')} mm, max|dy| {mmm('max_dy_mm', 1, '.1f')} mm"
          + ("; every start gave the same run (init noise 0: one trajectory repeated)" if same else ""))


def matrix_table(metrics: Dict[str, Any]) -> str:
  h = metrics["healthy"]
  cols = f"{'succ':>5s} {'v/v_h':>6s} {'drift':>7s} {'max|dy|':>7s}"
  w = len(cols)
  lines = [f"fault-tolerance matrix ({metrics['episodes']} starts each, {metrics['duration_s']:g} s, "
           f"{metrics['backend']}); healthy: success {h['success_rate']:.0%}, "
           f"v {h['mean_speed_mps']:.3f} m/s, drift {h['mean_lateral_drift_mm']:.1f} mm "
           f"(drift, max|dy|: episode means, mm)",
           f"{'':8s} | {'free':^{w}s} | {'locked':^{w}s}",
           f"{'joint':8s} | {cols} | {cols}"]
  lines.append("-" * len(lines[-1]))
  for j, row in metrics["matrix"].items():
    cells = []
    for k in ("free", "locked"):
      r = row[k]
      cells.append(f"{r['success_rate']:5.0%} {_fmt(r['speed_rel_healthy'], '.2f'):>6s} "
                   f"{r['mean_lateral_drift_mm']:7.1f} {r['mean_max_dy_mm']:7.1f}")
    lines.append(f"{j:8s} | {cells[0]} | {cells[1]}")
  return "\n".join(lines)


def write_json(path: str, obj) -> None:
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump(obj, f, indent=1, allow_nan=False, default=_json_default)
  os.replace(tmp, path)


def _json_default(x):
  if isinstance(x, (np.floating, np.integer, np.bool_)):
    return x.item()
  if isinstance(x, np.ndarray):
    return x.tolist()
  raise TypeError(f"not JSON serialisable: {type(x)}")
