"""The gait eval inside training: does the deterministic policy walk?

Every eval case (a deterministic fault spec) runs `episodes` robots from fixed
random starts for one whole episode (10 s), no exploration noise, no auto-reset,
all cases in one vmapped batch and one jitted `lax.scan`. Per robot:

  fell      a fall (or non-finite physics) at any step of the episode
  speed     (x(T) - x(0)) / T of the torso, m/s (counted only for robots up at T)
  drift     max_t |y(t) - y(0)| of the torso while up, m
  success   not fell and |speed - v_target| <= SPEED_TOL * v_target (the issue's
            "within +-20 % of the target"; at least 2 cm/s when v_target is 0)
  com_dx/dy the COM deviation of DESIGN.md: max_t |x(t) - x_h(t)| and |y(t) - y_h(t)| of the whole
            robot's centre of mass (`subtree_com` of the torso, as eval.py's, here as the physics
            step computed it: one substep behind qpos) against the healthy case's robot from the
            same start, m (counted where both stayed up; 0 for the healthy case itself, NaN where
            the cases include no 'none')

and per case the mean of each (speed and drift over the robots that did not fall). `summary`
adds `com_ratio`, the worst faulty case's max(com_dx / 8 mm, com_dy / 5 mm) (<= 1: the seed's COM
figures met), which `score` uses to break ties in success: of two evals that walk equally well,
the one whose faulty robot stays closer to the healthy one is the better policy.
Cases (`cases_for`): a fault spec with onset ranges runs at each range's lower bound and,
where the range allows it, ONSET_DELAY_S (0.2 s, the seed's seed-onset scenario) after it --
a fault that strikes once the robot walks, which the lower bound alone does not test (measured:
a CPU policy with 100 % on the lower bound fell 1.3 s into seed-onset) -- plus the healthy
robot; `random` runs the whole single-fault matrix (25 cases), and where its sampler lets two
joints fail (FaultConfig.max_joints >= 2, `--random-max-joints`) 24 double faults after them: 2
pairs of each of the 12 pair classes (front / rear / side / diagonal legs x free+free /
free+locked / locked+locked), drawn once from a fixed seed with onsets in the random-onset range
(`pairs.gait_pair_cases`); `none` runs the healthy robot. Every case counts in `min_success`,
so the gait stop and the best policy read the double faults too; `summary` adds the single and
the double cases' success apart and per pair class.
The fault states and start keys are built once, on the host, and passed to the jitted function
as arguments (`GaitEval.inputs`).
"""
from __future__ import annotations

import re
from typing import Callable, Dict, List, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad.sim import commands, faults
from mjx_quad.config import EnvConfig
from mjx_quad.evaluate import matrix_specs
from mjx_quad.evaluate import pairs

SPEED_TOL = 0.2
MIN_SPEED_BAND = 0.02  # m/s: the success band when v_target is ~0
EVAL_SEED = 12345       # the starts: fixed, so successive evals are comparable
METRICS = ("success", "fell", "speed", "drift", "com_dx", "com_dy")
SEED_COM_M = (0.008, 0.005)  # the seed's COM deviation figures, X and Y (m)
ONSET_DELAY_S = 0.2    # the second onset of a ranged fault spec's eval: the seed's seed-onset
_RANGE = re.compile(r"@\s*([0-9.eE+-]+)\s*\.\.\s*([0-9.eE+-]+)")


def cases_for(env_config: EnvConfig) -> List[str]:
  """The eval cases of a training fault spec (see the module docstring)."""
  spec = env_config.fault.strip()
  if spec == "random":
    cfg = env_config.fault_sampler
    return matrix_specs() + (pairs.gait_pair_cases(cfg.onset_range_s, env_config.episode_s)
                             if pairs.trains_pairs(cfg) else [])
  if spec == "none":
    return ["none"]
  at_lo = _RANGE.sub(lambda m: f"@{m.group(1)}", spec)
  cases = [at_lo]
  if any(float(hi) - float(lo) >= ONSET_DELAY_S for lo, hi in _RANGE.findall(spec)):
    later = _RANGE.sub(lambda m: f"@{_onset(float(m.group(1)), float(m.group(2)))}", spec)
    cases.append(later)
  for c in cases:
    faults.parse(c)  # deterministic now, or a clear error
  return cases + ["none"]


def _onset(lo: float, hi: float) -> str:
  """ONSET_DELAY_S after lo where the range reaches it (else lo), as a short decimal."""
  t = lo + ONSET_DELAY_S if hi - lo >= ONSET_DELAY_S else lo
  return f"{round(t, 6):g}"


class Inputs(NamedTuple):
  keys: jax.Array        # [C*E] start keys (the same E starts in every case)
  fault: faults.FaultState  # [C*E]


class GaitEval:
  """Builds the eval batch for `env` (the training env; faults are passed to its reset; a command
  policy's env is rebuilt to walk straight ahead, `commands.straight_ahead`)."""

  def __init__(self, env, cases: List[str], episodes: int, steps: int = 0):
    if episodes < 1:
      raise ValueError(f"eval episodes must be >= 1, got {episodes!r}")
    if env.config.commands is not None:
      env = type(env)(commands.straight_ahead(env.config))
    self.env = env
    self.cases = list(cases)
    self.episodes = episodes
    self.steps = steps or env.config.episode_steps
    C, E = len(self.cases), episodes
    keys = jax.random.split(jax.random.PRNGKey(EVAL_SEED), E)
    one = [faults.parse(s) for s in self.cases]
    fault = jax.tree.map(lambda *x: jnp.repeat(jnp.stack(x), E, axis=0), *one)
    self.inputs = Inputs(keys=jnp.tile(keys, (C, 1)), fault=fault)
    self.healthy = self.cases.index("none") if "none" in self.cases else None
    v = env.config.target_speed
    self.band = max(SPEED_TOL * abs(v), MIN_SPEED_BAND)

  def run(self, policy: Callable[[jax.Array], jax.Array], inputs: Inputs) -> Dict[str, jax.Array]:
    """policy(obs [B, D]) -> action [B, 12]; returns {metric: [C]} (see the module docstring)."""
    env = self.env
    state = jax.vmap(env.reset)(inputs.keys, inputs.fault)
    x0 = state.pipeline_state.qpos[:, 0]
    y0 = state.pipeline_state.qpos[:, 1]
    B = x0.shape[0]
    torso = env.robot.torso_id

    def body(carry, _):
      state, fell, drift = carry
      nxt = jax.vmap(env.step)(state, policy(state.obs))
      fell = fell | (nxt.metrics["fell"] > 0) | (nxt.metrics["nonfinite"] > 0)
      y = nxt.pipeline_state.qpos[:, 1]
      drift = jnp.where(fell, drift, jnp.maximum(drift, jnp.abs(y - y0)))
      return (nxt, fell, drift), nxt.pipeline_state.subtree_com[:, torso, :2]

    init = (state, jnp.zeros(B, bool), jnp.zeros(B, jnp.float32))
    (final, fell, drift), xy = jax.lax.scan(body, init, None, length=self.steps)  # xy [T, B, 2]
    duration = self.steps * env.config.control_dt
    speed = (final.pipeline_state.qpos[:, 0] - x0) / duration
    up = ~fell
    success = up & (jnp.abs(speed - env.config.target_speed) <= self.band)
    C, E = len(self.cases), self.episodes

    def per_case(x, mask=None):
      x = x.astype(jnp.float32).reshape(C, E)
      if mask is None:
        return jnp.mean(x, axis=1)
      m = mask.reshape(C, E).astype(jnp.float32)
      return jnp.where(jnp.sum(m, 1) > 0, jnp.sum(x * m, 1) / jnp.maximum(jnp.sum(m, 1), 1.0), jnp.nan)

    out = {"success": per_case(success), "fell": per_case(fell),
           "speed": per_case(speed, up), "drift": per_case(drift, up)}
    if self.healthy is None:
      out["com_dx"] = out["com_dy"] = jnp.full(C, jnp.nan, jnp.float32)
    else:
      xy = xy.reshape(self.steps, C, E, 2)
      dev = jnp.max(jnp.abs(xy - xy[:, self.healthy][:, None]), axis=0)  # [C, E, 2]
      both = up.reshape(C, E) & up.reshape(C, E)[self.healthy][None]
      out["com_dx"] = per_case(dev[..., 0].reshape(-1), both.reshape(-1))
      out["com_dy"] = per_case(dev[..., 1].reshape(-1), both.reshape(-1))
    return out


def summary(m: Dict[str, np.ndarray], cases: List[str]) -> Dict[str, float]:
  """Scalars of one learner's eval ({metric: [C]} on the host): the score and the stop test use
  `min_success` (the worst case). A matrix with double faults adds 'single/min_success',
  'single/mean_success' (healthy and the single faults), 'double/min_success',
  'double/mean_success' and 'double/<class>/success' (the mean over that pair class's cases)."""
  s = np.asarray(m["success"], np.float64)
  speed = np.asarray(m["speed"], np.float64)
  out = {"min_success": float(s.min()), "mean_success": float(s.mean()),
         "mean_speed": float(np.nanmean(speed)) if np.isfinite(speed).any() else float("nan"),
         "com_ratio": com_ratio(m, cases), **worst_com_mm(m, cases)}
  if len(cases) <= 4:  # per-case entries for a fault spec's few cases (not the 25-case matrix)
    for c, spec in enumerate(cases):
      for k in METRICS:
        out[f"{spec}/{k}"] = float(np.asarray(m[k])[c])
    return out
  classes = [pairs.case_class(c) for c in cases]
  if any(classes):  # the matrix with double faults: single and double apart, and per pair class
    double = np.array([c is not None for c in classes])
    for part, sel in (("single", ~double), ("double", double)):
      if sel.any():
        out[f"{part}/min_success"], out[f"{part}/mean_success"] = float(s[sel].min()), float(s[sel].mean())
    for name in dict.fromkeys(c for c in classes if c):  # first-seen order: RELATIONS x KIND_PAIRS
      out[f"double/{name}/success"] = float(np.mean([x for x, c in zip(s, classes) if c == name]))
  return out


def com_ratio(m: Dict[str, np.ndarray], cases: List[str]) -> float:
  """The worst faulty case's max(com_dx / 8 mm, com_dy / 5 mm); NaN without a measure."""
  r = [max(float(dx) / SEED_COM_M[0], float(dy) / SEED_COM_M[1])
       for c, dx, dy in zip(cases, np.asarray(m["com_dx"]), np.asarray(m["com_dy"]))
       if c != "none" and np.isfinite(dx) and np.isfinite(dy)]
  return max(r) if r else float("nan")


def worst_com_mm(m: Dict[str, np.ndarray], cases: List[str]) -> Dict[str, float]:
  """The largest com_dx and com_dy over the faulty cases, in mm (NaN without a measure)."""
  out = {}
  for k in ("com_dx", "com_dy"):
    v = [float(x) for c, x in zip(cases, np.asarray(m[k])) if c != "none"]
    v = [x for x in v if np.isfinite(x)]
    out[f"{k}_mm"] = max(v) * 1e3 if v else float("nan")
  return out


def score(s: Dict[str, float]):
  """Orders evals of a learner: worst-case success first, then mean success, then the closer COM
  path (lower com_ratio; an eval without one ranks below one with it)."""
  c = s.get("com_ratio", float("nan"))
  return (s["min_success"], s["mean_success"], -c if np.isfinite(c) else -np.inf)
