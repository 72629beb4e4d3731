"""Joint faults: the spec grammar, per-robot fault state, samplers and masks (pure).

Grammar (shared by train.py / eval.py `--fault`):

    none                           healthy robot
    random                         drawn per robot at every reset from a FaultConfig
    FR_knee:free                   free-swinging from t = 0
    FR_knee:free@0.2               ... from t = 0.2 s
    FR_knee:free@0..3              ... onset drawn uniformly in [0, 3] s at every reset
    RL_hip:locked@1.5              locked at its angle at t = 1.5 s
    RL_hip:locked=0.6@1.5          locked at the given joint angle (rad) from t = 1.5 s
    FR_knee:locked@1.5,RL_hip:free several faults, comma separated

Every joint has its own onset, so a robot may lose several joints at different
times. A `FaultState` is a pytree of per-joint arrays (leading axis 12) and is
vmapped with the robot: every robot of a batch can carry a different fault.
"""
from __future__ import annotations

import dataclasses
import math
import re
from typing import Optional, Tuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad.sim import robot
from mjx_quad.config import FaultConfig

KINDS = ("free", "locked")
_N = robot.NUM_JOINTS
LEG_OF = np.array([robot.LEGS.index(n.split("_")[0]) for n in robot.JOINT_NAMES])  # joint -> leg
_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_ENTRY = re.compile(
    rf"^(?P<joint>[A-Za-z_]+):(?P<kind>[A-Za-z]+)(?:=(?P<angle>{_NUM}))?"
    rf"(?:@(?P<lo>{_NUM})(?:\.\.(?P<hi>{_NUM}))?)?$")


@flax.struct.dataclass
class FaultState:
  """One robot's faults. Arrays over the 12 joints in `robot.JOINT_NAMES` order.

  free, locked: which joints fail, and how (never both on one joint).
  onset_s: fault time of each joint (inf for a healthy joint).
  lock_angle: angle a locked joint is held at; NaN = its angle at onset.
  """
  free: jax.Array
  locked: jax.Array
  onset_s: jax.Array
  lock_angle: jax.Array


@dataclasses.dataclass(frozen=True)
class FaultEntry:
  joint: int
  kind: str
  onset_lo: float
  onset_hi: float
  angle: Optional[float] = None


@dataclasses.dataclass(frozen=True)
class FaultSpec:
  """A parsed spec (hashable, static under jit)."""
  text: str
  entries: Tuple[FaultEntry, ...] = ()
  random: bool = False

  @property
  def deterministic(self) -> bool:
    return not self.random and all(e.onset_lo == e.onset_hi for e in self.entries)


def healthy() -> FaultState:
  return FaultState(
      free=jnp.zeros(_N, bool), locked=jnp.zeros(_N, bool),
      onset_s=jnp.full(_N, jnp.inf, jnp.float32), lock_angle=jnp.full(_N, jnp.nan, jnp.float32))


def parse_spec(spec: str) -> FaultSpec:
  """Parses the grammar above; a malformed spec raises a one-line ValueError naming it."""
  if not isinstance(spec, str):
    raise ValueError(f"fault spec must be a string, got {spec!r}")
  text = spec.strip()
  if text in ("", "none", "healthy"):
    return FaultSpec(text="none")
  if text == "random":
    return FaultSpec(text="random", random=True)
  entries = []
  seen = set()
  for part in text.split(","):
    part = part.strip()
    m = _ENTRY.match(part)
    if not m:
      raise ValueError(
          f"malformed fault spec {part!r} in {spec!r}: expected JOINT:KIND[=ANGLE][@ONSET[..ONSET]], "
          f"e.g. 'FR_knee:free@0.2'")
    j = robot.joint_index(m["joint"])
    kind = m["kind"]
    if kind not in KINDS:
      raise ValueError(f"unknown fault kind {kind!r} in {part!r}; expected 'free' or 'locked'")
    if j in seen:
      raise ValueError(f"joint {m['joint']!r} appears twice in fault spec {spec!r}")
    seen.add(j)
    lo = float(m["lo"]) if m["lo"] is not None else 0.0
    hi = float(m["hi"]) if m["hi"] is not None else lo
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi < 0:
      raise ValueError(f"fault onset must be >= 0 s, got {part!r}")
    if hi < lo:
      raise ValueError(f"fault onset range must be increasing, got {part!r}")
    angle = None
    if m["angle"] is not None:
      if kind != "locked":
        raise ValueError(f"only a locked fault takes an angle, got {part!r}")
      angle = float(m["angle"])
    entries.append(FaultEntry(joint=j, kind=kind, onset_lo=lo, onset_hi=hi, angle=angle))
  return FaultSpec(text=text, entries=tuple(entries))


def _from_entries(entries, onsets) -> FaultState:
  free = np.zeros(_N, bool)
  locked = np.zeros(_N, bool)
  angle = np.full(_N, np.nan, np.float32)
  idx = np.array([e.joint for e in entries], np.int32)
  for e in entries:
    (free if e.kind == "free" else locked)[e.joint] = True
    if e.angle is not None:
      angle[e.joint] = e.angle
  onset = jnp.full(_N, jnp.inf, jnp.float32)
  if len(entries):
    onset = onset.at[idx].set(jnp.asarray(onsets, jnp.float32))
  return FaultState(free=jnp.asarray(free), locked=jnp.asarray(locked), onset_s=onset,
                    lock_angle=jnp.asarray(angle))


def parse(spec: str) -> FaultState:
  """A deterministic spec -> the FaultState of one robot.

  'random' and onset ranges are distributions, not states: use `sample`.
  """
  fs = parse_spec(spec)
  if not fs.deterministic:
    raise ValueError(f"fault spec {spec!r} is a distribution; use faults.sample(parse_spec(spec), ...)")
  return _from_entries(fs.entries, [e.onset_lo for e in fs.entries])


# The conditions of `weights` (sample, prior_weights): healthy, then every joint x kind, in the
# order of eval.py's matrix ("none", "FR_abd:free", "FR_abd:locked", "FR_hip:free", ...).
NUM_CONDITIONS = 1 + 2 * _N


def condition_names() -> Tuple[str, ...]:
  return ("none",) + tuple(f"{j}:{k}" for j in robot.JOINT_NAMES for k in KINDS)


def _eligible(cfg: FaultConfig) -> np.ndarray:
  return np.array([robot.joint_index(n) for n in cfg.joints] if cfg.joints else np.arange(_N))


def prior_weights(cfg: FaultConfig) -> np.ndarray:
  """The share of each condition (healthy, joint x kind) of the first failed joint that the
  unweighted 'random' sampler draws: healthy_prob, the rest uniform over the eligible joints,
  split locked_prob : 1 - locked_prob. `sample(..., weights=prior_weights(cfg))` has the same law
  as `sample(...)`."""
  w = np.zeros(NUM_CONDITIONS, np.float64)
  w[0] = cfg.healthy_prob
  el = _eligible(cfg)
  for j in el:
    w[1 + 2 * j] = (1.0 - cfg.healthy_prob) * (1.0 - cfg.locked_prob) / len(el)
    w[2 + 2 * j] = (1.0 - cfg.healthy_prob) * cfg.locked_prob / len(el)
  return w.astype(np.float32)


def sample(spec: FaultSpec, cfg: FaultConfig, key: jax.Array, weights: Optional[jax.Array] = None,
           onset_scale: Optional[jax.Array] = None) -> FaultState:
  """Draws one robot's FaultState from a spec (pure, jittable; vmap over keys).

  'random' (cfg): healthy with probability healthy_prob; else n failed joints, n uniform in
  1..max_joints (capped by the legs that have an eligible joint), each on a different leg: the
  first joint uniform over the eligible ones, each next one uniform over the eligible joints of
  the legs not yet hit. Each failed joint independently locks with probability locked_prob
  (else swings free) and has its own onset, uniform in onset_range_s.

  weights ([NUM_CONDITIONS], traced; 'random' only): the probabilities (up to a factor) of
  healthy and of each joint x kind for the FIRST failed joint, replacing healthy_prob, the
  uniform joint and locked_prob for it (balanced sampling and the curriculum set them; further
  joints are drawn as above). onset_scale (traced, in [0, 1]): onsets uniform in
  [lo, lo + onset_scale * (hi - lo)] (the curriculum's widening onset range).
  """
  if not spec.random:
    lo = jnp.asarray([e.onset_lo for e in spec.entries], jnp.float32)
    hi = jnp.asarray([e.onset_hi for e in spec.entries], jnp.float32)
    onsets = lo + (hi - lo) * jax.random.uniform(key, lo.shape)
    return _from_entries(spec.entries, onsets)
  eligible = _eligible(cfg)
  n_max = min(cfg.max_joints, len(set(LEG_OF[eligible].tolist())))  # at most one joint per leg
  k_h, k_n, k_perm, k_kind, k_on = jax.random.split(key, 5)
  lock = jax.random.uniform(k_kind, (_N,)) < cfg.locked_prob
  first = None
  if weights is None:
    is_healthy = jax.random.uniform(k_h) < cfg.healthy_prob
  else:
    allowed = prior_weights(cfg) > 0
    allowed[0] = True  # healthy is always a condition (a curriculum may ask for it at healthy_prob 0)
    w = jnp.asarray(weights, jnp.float32) * jnp.asarray(allowed, jnp.float32)
    c = jax.random.categorical(k_h, jnp.log(jnp.maximum(w, 0.0)))
    is_healthy = c == 0
    first = (c - 1) // 2
    lock = jnp.where(jnp.arange(_N) == first, (c - 1) % 2 == 1, lock)
  n = jax.random.randint(k_n, (), 1, n_max + 1)
  # a uniformly random order of the eligible joints (ineligible: last); the failed joints are
  # the first n of that order whose leg has no failed joint yet (a weighted draw puts its
  # condition's joint first)
  rank = jnp.full(_N, _N, jnp.int32).at[jnp.asarray(eligible)].set(
      jnp.argsort(jax.random.uniform(k_perm, (len(eligible),))).astype(jnp.int32))
  if first is not None:
    rank = jnp.where(jnp.arange(_N) == first, -1, rank)
  same_leg = jnp.asarray(LEG_OF[:, None] == LEG_OF[None, :])
  fails = jnp.zeros(_N, bool)
  for i in range(n_max):
    leg_taken = jnp.any(same_leg & fails[None, :], axis=1)
    j = jnp.argmin(jnp.where(leg_taken, _N, rank))
    fails = fails | ((jnp.arange(_N) == j) & (i < n))
  fails = fails & ~is_healthy
  lo, hi = cfg.onset_range_s
  span = (hi - lo) if onset_scale is None else (hi - lo) * jnp.clip(onset_scale, 0.0, 1.0)
  onset = lo + span * jax.random.uniform(k_on, (_N,))
  return FaultState(
      free=fails & ~lock, locked=fails & lock,
      onset_s=jnp.where(fails, onset, jnp.inf).astype(jnp.float32),
      lock_angle=jnp.full(_N, jnp.nan, jnp.float32))


def active(fault: FaultState, t: jax.Array) -> Tuple[jax.Array, jax.Array]:
  """(free_now, locked_now): the faults in effect at time t (onset inclusive)."""
  on = t >= fault.onset_s
  return fault.free & on, fault.locked & on


def mask_torque(tau: jax.Array, fault: FaultState, t: jax.Array) -> jax.Array:
  """Motor torque after the fault: exactly 0 on free-swinging and on locked joints."""
  free_now, locked_now = active(fault, t)
  return jnp.where(free_now | locked_now, 0.0, tau)


def describe(fault: FaultState) -> str:
  """Human-readable spec of one (unbatched, concrete) FaultState."""
  free = np.asarray(fault.free)
  locked = np.asarray(fault.locked)
  onset = np.asarray(fault.onset_s)
  angle = np.asarray(fault.lock_angle)
  parts = []
  for j, name in enumerate(robot.JOINT_NAMES):
    if free[j] or locked[j]:
      s = f"{name}:{'free' if free[j] else 'locked'}"
      if locked[j] and np.isfinite(angle[j]):
        s += f"={angle[j]:g}"
      if onset[j] > 0:
        s += f"@{onset[j]:g}"
      parts.append(s)
  return ",".join(parts) or "none"
