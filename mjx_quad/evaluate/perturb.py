"""Perturbed physics for the native-MuJoCo backend: a `DRConfig` applied to a per-robot copy of
the MjModel and in the control loop exactly as its docstring says (mjx_quad/config.py; MJX's twin
is mjx_quad/sim/randomize.py), plus two switches only native MuJoCo runs: the accurate solver and
a rough floor. A `Perturbation` is plain data (`to_dict` / `from_dict`), so another harness can
reproduce it.

Per robot (pure functions of the robot's start key, so every fault case of one start sees the
same draws):

* `sample`: the draw. lo == hi is that value on every robot; else uniform (per joint where the
  docstring says so); latency in whole physics steps, round(latency_s / dt), uniform over the
  integers when lo < hi (as randomize.sample).
* `robot_model`: a copy of the model with geom_friction[:, 0] *= friction; body_mass *= mass_scale,
  then + torso_mass_add on the torso; body_inertia *= mass_scale; the torso's body_ipos +=
  com_offset; the 12 joints' dof_damping / dof_armature / dof_frictionloss *= their draws;
  body_subtreemass recomputed from the new masses (native mj_comPos divides by it; MJX sums the
  masses itself); nothing else is recompiled (as MJX: dof_invweight0 etc. stay the nominal model's).
  solver 'accurate': opt.integrator implicitfast, opt.iterations 100 (all else the model's).
* `acting_step`: latency at substep resolution: the action of control step k acts from physics
  substep round(latency / dt) after the step's start on; earlier substeps keep older actions
  (zeros before the first one).
* `kick`: a push: at the first control step that starts at or after the push time the torso's
  qvel[0:2] += speed * (cos theta, sin theta), theta uniform in [0, 2 pi); the next push time is
  the last + a draw of push_interval_s. The first push time is `push_window_s` (uniform), if
  given, else uniform in [0, a draw of push_interval_s] (the DRConfig's rule).
* `add_noise`: uniform in [-1, 1] * noise_level * OBS_NOISE_SCALE[term] on each measured quantity
  that has a scale, before the observation's scaling (the history then holds the noisy values).
* `gyro_sign`: the sign s of a robot's gyro bias (Perturbation.gyro_bias), +-1 with equal odds.

Rough floor (`rough_model`), through mujoco.MjSpec on a fresh copy of the world: ROUGH_FLOOR's
random 0-2 cm domes on the plane ('rough'), or HFIELD_FLOOR's height field ('hfield', see why it
is not the named variant).
"""
from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any, Dict, Optional, Tuple

import numpy as np

from mjx_quad.config import OBS_NOISE_SCALE, DRConfig

FLOORS = ("flat", "rough", "hfield")
SOLVERS = ("model", "accurate")
ACCURATE_SOLVER = {"integrator": "implicitfast", "iterations": 100}
# The rough floor ('rough'): domes on the plane floor, one per point of a grid spacing_m apart over
# x_m x y_m (x-major), each a sphere geom of radius_m (collision settings and friction the floor's)
# sunk so that its top stands h above the floor; per point, in order, from numpy's
# default_rng(seed): a jitter (dx, dy) uniform in +-jitter_m, then h uniform in height_m.
ROUGH_FLOOR = {"spacing_m": 0.2, "jitter_m": 0.05, "radius_m": 0.1, "height_m": (0.0, 0.02),
               "x_m": (-1.5, 5.5), "y_m": (-2.5, 2.5), "seed": 0}
# 'hfield': the plane turned into a height field of (2 * half_size_m / spacing_m + 1)^2 samples,
# uniform in [0, 1) from default_rng(seed), row-major (MuJoCo rescales them to [0, 1]), times
# bump_m, the geom bump_m / 2 below the plane. Not a named variant: this model's soft feet sink up
# to 3 cm, deeper than their 2.2 cm radius, and MuJoCo's height-field prisms then give contacts on
# their internal side faces with horizontal normals: even a flat height field (bump_m ~ 0) fells
# the nominal gait within 2 s, which the domes' sphere-sphere contacts do not.
HFIELD_FLOOR = {"half_size_m": 5.0, "spacing_m": 0.1, "bump_m": 0.02, "base_m": 0.1, "seed": 0}
STREAMS = {"draw": 0xd1, "push_time": 0x7e, "push": 0x9b, "noise": 0x5e, "gyro": 0x6b}  # one numpy stream per purpose per robot


@dataclasses.dataclass(frozen=True)
class Perturbation:
  """What a robustness variant changes: a DRConfig (both backends) + native-only switches.

  push_window_s: (lo, hi) s: the first kick's time, uniform in it (None: the DRConfig's rule).
  gyro_bias:     rad/s (native only): an IMU whose gyro reads the torso's body-z rate + s * bias and
                 whose yaw, integrated from it, drifts by s * bias * t: the heading term and the
                 odometry's rotation see the yaw + s * bias * t (gravity and the estimator's body
                 velocity do not depend on the yaw); s = +-1 per robot from its start key."""
  dr: DRConfig = DRConfig()
  floor: str = "flat"
  solver: str = "model"
  push_window_s: Optional[Tuple[float, float]] = None
  gyro_bias: float = 0.0

  def __post_init__(self):
    if not isinstance(self.dr, DRConfig):
      raise ValueError(f"Perturbation.dr must be a DRConfig, got {type(self.dr).__name__}")
    if self.floor not in FLOORS:
      raise ValueError(f"floor must be one of {', '.join(FLOORS)}, got {self.floor!r}")
    if self.solver not in SOLVERS:
      raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
    w = self.push_window_s
    if w is not None:
      w = tuple(float(x) for x in w)
      object.__setattr__(self, "push_window_s", w)
      if len(w) != 2 or not (0.0 <= w[0] <= w[1] < math.inf):
        raise ValueError(f"push_window_s must be (lo, hi) with 0 <= lo <= hi, got {w!r}")
      if self.dr.push_speed == (0.0, 0.0):
        raise ValueError("push_window_s needs a push: DRConfig.push_speed is (0, 0)")
    if not (isinstance(self.gyro_bias, (int, float)) and 0.0 <= self.gyro_bias < math.inf):
      raise ValueError(f"gyro_bias must be a finite rate >= 0 rad/s, got {self.gyro_bias!r}")
    object.__setattr__(self, "gyro_bias", float(self.gyro_bias))

  @property
  def native_only(self) -> Tuple[str, ...]:
    """What MJX cannot run of this perturbation (empty: both backends)."""
    return tuple(w for w, on in ((f"the {self.floor} floor", self.floor != "flat"),
                                 ("the accurate solver (implicitfast, 100 iterations)",
                                  self.solver != "model"),
                                 (f"a gyro bias of {self.gyro_bias:g} rad/s", self.gyro_bias != 0.0)) if on)

  def to_dict(self) -> Dict[str, Any]:
    d = {f.name: getattr(self.dr, f.name) for f in dataclasses.fields(DRConfig)}
    return {"dr": {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()},
            "floor": self.floor, "solver": self.solver,
            "push_window_s": None if self.push_window_s is None else list(self.push_window_s),
            "gyro_bias": self.gyro_bias}

  @classmethod
  def from_dict(cls, d: Dict[str, Any]) -> "Perturbation":
    return cls(dr=DRConfig(**d.get("dr", {})), floor=d.get("floor", "flat"),
               solver=d.get("solver", "model"), push_window_s=d.get("push_window_s"),
               gyro_bias=d.get("gyro_bias", 0.0))


def robot_rng(key, stream: str) -> np.random.Generator:
  """A robot's numpy generator for one purpose, from its start key (a jax PRNG key's 2 uint32)."""
  return np.random.default_rng([int(x) for x in np.asarray(key, np.uint32).ravel()] + [STREAMS[stream]])


def gyro_sign(key) -> float:
  """The sign of a robot's gyro bias: +-1 with equal odds, from its start key."""
  return 1.0 if robot_rng(key, "gyro").random() < 0.5 else -1.0


def _u(rng: np.random.Generator, r, shape=()) -> np.ndarray:
  lo, hi = r
  return np.full(shape, lo, np.float64) if lo == hi else rng.uniform(lo, hi, shape)


def latency_substeps(dr: DRConfig, physics_dt: float) -> Tuple[int, int]:
  return tuple(int(round(x / physics_dt)) for x in dr.latency_s)


def first_push_time(p: Perturbation, key) -> float:
  """When a robot's first kick is due (s): push_window_s, else U[0, 1] * a draw of the interval."""
  rng = robot_rng(key, "push_time")
  if p.push_window_s is not None:
    return float(_u(rng, p.push_window_s))
  return float(rng.uniform() * _u(rng, p.dr.push_interval_s))


def sample(p: Perturbation, key, nj: int, physics_dt: float) -> Dict[str, Any]:
  """One robot's draw of p.dr (numpy), with its push generator and first push time."""
  dr, rng = p.dr, robot_rng(key, "draw")
  lat = latency_substeps(dr, physics_dt)
  return {
      "friction": float(_u(rng, dr.friction)),
      "mass_scale": float(_u(rng, dr.mass_scale)),
      "torso_mass_add": float(_u(rng, dr.torso_mass_add)),
      "com_offset": _u(rng, (-dr.com_offset, dr.com_offset), (3,)),
      "damping_scale": _u(rng, dr.damping_scale, (nj,)),
      "armature_scale": _u(rng, dr.armature_scale, (nj,)),
      "frictionloss_scale": _u(rng, dr.frictionloss_scale, (nj,)),
      "motor_strength": _u(rng, dr.motor_strength, (nj,)),
      "kp_scale": _u(rng, dr.kp_scale, (nj,)),
      "kd_scale": _u(rng, dr.kd_scale, (nj,)),
      "latency": lat[0] if lat[0] == lat[1] else int(rng.integers(lat[0], lat[1] + 1)),
      "push_t": first_push_time(p, key) if dr.push_speed != (0.0, 0.0) else math.inf,
      "push_rng": robot_rng(key, "push"),  # kick directions, speeds and later intervals
  }


def subtree_mass(m) -> np.ndarray:
  """Each body's subtree mass from body_mass (what mj_setConst computes)."""
  out = np.array(m.body_mass, np.float64)
  for b in range(m.nbody - 1, 0, -1):
    out[m.body_parentid[b]] += out[b]
  return out


def robot_model(base, draw: Dict[str, Any], p: Perturbation, torso: int, dadr: np.ndarray):
  """A copy of the MjModel `base` under one robot's draw and p's solver (see the module doc)."""
  import mujoco
  m = copy.deepcopy(base)
  m.geom_friction[:, 0] *= draw["friction"]
  m.body_mass[:] *= draw["mass_scale"]
  m.body_mass[torso] += draw["torso_mass_add"]
  m.body_inertia[:] *= draw["mass_scale"]
  m.body_ipos[torso] += draw["com_offset"]
  m.body_subtreemass[:] = subtree_mass(m)
  m.dof_damping[dadr] *= draw["damping_scale"]
  m.dof_armature[dadr] *= draw["armature_scale"]
  m.dof_frictionloss[dadr] *= draw["frictionloss_scale"]
  if p.solver == "accurate":
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    m.opt.iterations = ACCURATE_SOLVER["iterations"]
  return m


def acting_step(k: int, i: int, latency: int, substeps: int) -> int:
  """The control step whose action acts at substep i of control step k under `latency` physics
  steps: the newest one computed at least `latency` substeps before (< 0: none yet, zeros)."""
  return (k * substeps + i - latency) // substeps


def kick(p: Perturbation, draw: Dict[str, Any], t: float, tol: float) -> Optional[np.ndarray]:
  """The horizontal torso velocity kick (m/s, [2]) due at time t, or None; advances draw['push_t']."""
  if t + tol < draw["push_t"]:
    return None
  rng = draw["push_rng"]
  theta = rng.uniform(0.0, 2.0 * math.pi)
  speed = float(_u(rng, p.dr.push_speed))
  draw["push_t"] += float(_u(rng, p.dr.push_interval_s))
  return speed * np.array([math.cos(theta), math.sin(theta)])


def add_noise(dr: DRConfig, rng: np.random.Generator, measured: Dict[str, np.ndarray]
              ) -> Dict[str, np.ndarray]:
  """Uniform sensor noise (OBS_NOISE_SCALE * noise_level) on the measured quantities."""
  if dr.noise_level == 0:
    return measured
  out = dict(measured)
  for name in sorted(n for n in measured if n in OBS_NOISE_SCALE):
    x = np.asarray(measured[name], np.float64)
    out[name] = x + dr.noise_level * OBS_NOISE_SCALE[name] * rng.uniform(-1.0, 1.0, x.shape)
  return out


def rough_model(model_path: str, world=None, floor: str = "rough"):
  """The world with a rough floor (see the module doc), through MjSpec on a fresh copy: our MJCF
  read again (robot None), else the robot spec's built world, whose MjSpec `world.World` must keep
  as `mjspec`. Body, joint, actuator and equality ids stay the same ('hfield': geom ids too)."""
  import mujoco
  if world is None:
    ms = mujoco.MjSpec.from_file(model_path)
  elif getattr(world, "mjspec", None) is not None:
    ms = world.mjspec.copy()
  else:
    raise ValueError(f"the rough floor needs the MjSpec of robot {world.spec.name!r}'s world "
                     f"(mjx_quad.sim.world.World.mjspec), which this version does not keep")
  planes = [g for g in ms.worldbody.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
  if not planes:
    raise ValueError(f"the rough floor lies on a plane floor, and {model_path!r} has none")
  if floor == "hfield":
    r = HFIELD_FLOOR
    n = int(round(2 * r["half_size_m"] / r["spacing_m"])) + 1
    h = np.random.default_rng(r["seed"]).uniform(0.0, 1.0, n * n)
    ms.add_hfield(name="rough_floor", nrow=n, ncol=n, userdata=h.tolist(),
                  size=[r["half_size_m"], r["half_size_m"], r["bump_m"], r["base_m"]])
    for g in planes:
      g.type, g.hfieldname = mujoco.mjtGeom.mjGEOM_HFIELD, "rough_floor"
      g.pos = [g.pos[0], g.pos[1], g.pos[2] - r["bump_m"] / 2]
    return ms.compile()
  r, f = ROUGH_FLOOR, planes[0]
  rng = np.random.default_rng(r["seed"])
  grid = [np.arange(lo, hi + 1e-9, r["spacing_m"]) for lo, hi in (r["x_m"], r["y_m"])]
  for x in grid[0]:
    for y in grid[1]:
      jx, jy = rng.uniform(-r["jitter_m"], r["jitter_m"], 2)
      h = rng.uniform(*r["height_m"])
      ms.worldbody.add_geom(name=f"bump_{x:+.2f}_{y:+.2f}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                            size=[r["radius_m"], 0, 0], pos=[x + jx, y + jy, f.pos[2] + h - r["radius_m"]],
                            contype=f.contype, conaffinity=f.conaffinity, condim=f.condim,
                            friction=list(f.friction), rgba=[0.45, 0.45, 0.5, 1.0])
  return ms.compile()
