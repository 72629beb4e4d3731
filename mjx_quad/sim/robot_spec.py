"""Robot specs: which parts of a user's MJCF are the 12 joints, torso, feet and standing pose.

A spec is a small JSON file next to (or pointing at) an unmodified MJCF:

  {
    "name": "go2",
    "mjcf": "go2.xml",                       # relative to the spec file
    "joints": ["FR_hip_joint", "FR_thigh_joint", "FR_calf_joint", ...],   # 12, in our
                                             # FR FL RR RL x abd hip knee order
    "torso": "base",                         # the free-jointed body
    "feet": ["FR", "FL", "RR", "RL"],        # the four foot geoms, same leg order
    "keyframe": "home",                      # the standing pose
    "nominal_height": 0.283,                 # torso z under the PD hold (z_nom of r_Fs), m
    # optional:
    "kp": 60.0, "kd": 1.5, "torque_limit": 25.0,  # default: the model's position servos
                                             # (kp, kv, forcerange) if it has them, else ours;
                                             # torque_limit may be 12 numbers, one per joint
    "timestep": 0.005,                       # physics dt of the built world (default 0.005)
    "keep_collisions": false                 # true keeps the model's own collisions
  }

`load(path)` reads and validates it (the JSON fields, then the names against the parsed MJCF):
a missing or non-hinge joint, a wrong foot geom, a missing torso or keyframe fails with a
one-line `ValueError` that names it. `mjx_quad.sim.world.build` turns a spec into the MJX world.
Our own robot's spec is `models/quadruped.json`.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from typing import Any, Dict, Optional, Tuple, Union

import mujoco

from mjx_quad.sim import robot

REQUIRED = ("mjcf", "joints", "torso", "feet", "keyframe", "nominal_height")
OPTIONAL = ("name", "kp", "kd", "torque_limit", "timestep", "keep_collisions", "comment", "source")
DEFAULT_TIMESTEP = 0.005
DEFAULT_SPEC = os.path.join(robot.MODEL_DIR, "quadruped.json")


@dataclasses.dataclass(frozen=True)
class RobotSpec:
  """A validated robot spec. Names are the MJCF's; order is ours (robot.JOINT_NAMES, robot.LEGS)."""
  path: str                      # absolute path of the spec file
  name: str
  mjcf: str                      # absolute path of the MJCF
  joints: Tuple[str, ...]        # 12 model joint names, robot.JOINT_NAMES order
  torso: str
  feet: Tuple[str, ...]          # 4 model geom names, robot.LEGS order
  keyframe: str
  nominal_height: float
  kp: Optional[float] = None
  kd: Optional[float] = None
  torque_limit: Optional[Union[float, Tuple[float, ...]]] = None  # one limit, or one per joint
  timestep: float = DEFAULT_TIMESTEP
  keep_collisions: bool = False

  @property
  def dir(self) -> str:
    return os.path.dirname(self.path)

  def semantic(self) -> Dict[str, Any]:
    """The fields that define the robot (no paths): part of its identity."""
    return {"name": self.name, "joints": list(self.joints), "torso": self.torso, "feet": list(self.feet),
            "keyframe": self.keyframe, "nominal_height": self.nominal_height, "kp": self.kp,
            "kd": self.kd, "torque_limit": self.torque_limit, "timestep": self.timestep,
            "keep_collisions": self.keep_collisions}


def file_sha256(path: str) -> str:
  with open(path, "rb") as f:
    return hashlib.sha256(f.read()).hexdigest()


def resolve_path(path: str) -> str:
  """A spec path as given (absolute or relative to the working directory), else relative to the
  packaged models/ ('go2', 'go2/go2.json', 'models/go2/go2.json' all name the vendored Go2)."""
  if os.path.isfile(path):
    return os.path.realpath(path)
  rel = path[len("models/"):] if path.startswith("models/") else path
  stem = os.path.splitext(os.path.basename(rel))[0]
  tail = os.path.join(os.path.basename(os.path.dirname(rel)), os.path.basename(rel))
  # a path recorded on another machine (.../models/go2/go2.json) finds the packaged copy
  if os.path.basename(os.path.dirname(rel)) == "models":
    tail = os.path.basename(rel)
  for cand in (rel, rel + ".json", os.path.join(rel, stem + ".json"), tail):
    p = os.path.join(robot.MODEL_DIR, cand)
    if os.path.isfile(p):
      return os.path.realpath(p)
  raise ValueError(f"robot spec not found: {path!r}")


def _fail(path: str, msg: str):
  raise ValueError(f"robot spec {path}: {msg}")


def _names(path: str, d: dict, key: str, n: int) -> Tuple[str, ...]:
  v = d[key]
  if not isinstance(v, list) or len(v) != n or not all(isinstance(x, str) and x for x in v):
    _fail(path, f"{key!r} must be a list of {n} names, got {v!r}")
  if len(set(v)) != n:
    _fail(path, f"{key!r} names must be distinct, got {v!r}")
  return tuple(v)


def _number(path: str, d: dict, key: str, positive: bool = True) -> Optional[float]:
  v = d.get(key)
  if v is None:
    return None
  if isinstance(v, bool) or not isinstance(v, (int, float)) or (positive and not v > 0):
    _fail(path, f"{key!r} must be a {'positive ' if positive else ''}number, got {v!r}")
  return float(v)


def _limits(path: str, d: dict):
  """'torque_limit': one positive number, or a list of one per joint (in 'joints' order)."""
  v = d.get("torque_limit")
  if isinstance(v, list):
    if len(v) != robot.NUM_JOINTS or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in v):
      _fail(path, f"'torque_limit' must be a positive number or {robot.NUM_JOINTS} positive numbers "
                  f"(one per joint), got {v!r}")
    return tuple(float(x) for x in v)
  return _number(path, d, "torque_limit")


def load(path: str, check_model: bool = True) -> RobotSpec:
  """Reads and validates a spec (and, with check_model, its names against the parsed MJCF)."""
  path = resolve_path(path)
  try:
    with open(path) as f:
      d = json.load(f)
  except (json.JSONDecodeError, UnicodeDecodeError) as e:
    _fail(path, f"not valid JSON ({e})")
  if not isinstance(d, dict):
    _fail(path, "must hold a JSON object")
  missing = [k for k in REQUIRED if k not in d]
  if missing:
    _fail(path, f"lacks {', '.join(repr(k) for k in missing)}")
  unknown = sorted(set(d) - set(REQUIRED) - set(OPTIONAL))
  if unknown:
    _fail(path, f"unknown fields {unknown!r}")
  for key in ("mjcf", "torso", "keyframe"):
    if not isinstance(d[key], str) or not d[key]:
      _fail(path, f"{key!r} must be a name, got {d[key]!r}")
  mjcf = os.path.normpath(os.path.join(os.path.dirname(path), d["mjcf"]))
  if not os.path.isfile(mjcf):
    _fail(path, f"MJCF file not found: {mjcf}")
  keep = d.get("keep_collisions", False)
  if not isinstance(keep, bool):
    _fail(path, f"'keep_collisions' must be true or false, got {keep!r}")
  spec = RobotSpec(
      path=path,
      name=str(d.get("name") or os.path.splitext(os.path.basename(path))[0]),
      mjcf=mjcf,
      joints=_names(path, d, "joints", robot.NUM_JOINTS),
      torso=d["torso"],
      feet=_names(path, d, "feet", len(robot.LEGS)),
      keyframe=d["keyframe"],
      nominal_height=_number(path, d, "nominal_height"),
      kp=_number(path, d, "kp"),
      kd=_number(path, d, "kd", positive=False),
      torque_limit=_limits(path, d),
      timestep=_number(path, d, "timestep") or DEFAULT_TIMESTEP,
      keep_collisions=keep,
  )
  if spec.kd is not None and spec.kd < 0:
    _fail(path, f"'kd' must be >= 0, got {spec.kd!r}")
  if check_model:
    check_names(spec, parse(spec))
  return spec


def parse(spec: RobotSpec) -> mujoco.MjSpec:
  """The user's MJCF as an (uncompiled) MjSpec; the file is only read."""
  try:
    return mujoco.MjSpec.from_file(spec.mjcf)
  except Exception as e:  # mujoco raises ValueError/RuntimeError/FatalError with multi-line text
    _fail(spec.path, f"MuJoCo cannot parse {spec.mjcf}: {str(e).strip().splitlines()[0]}")


def _ancestors(body) -> list:
  out = []
  while body is not None and body.name != "world":
    out.append(body)
    parent = body.parent
    if parent is None or parent is body:
      break
    body = parent
  return out


def check_names(spec: RobotSpec, ms: mujoco.MjSpec) -> None:
  """Every name of the spec exists in the MJCF and is of the right kind (one-line ValueError)."""
  p = spec.path
  joint_body = {}
  for ours, name in zip(robot.JOINT_NAMES, spec.joints):
    j = ms.joint(name)
    if j is None:
      _fail(p, f"joint {name!r} (our {ours}) not found in {os.path.basename(spec.mjcf)}")
    if j.type != mujoco.mjtJoint.mjJNT_HINGE:
      _fail(p, f"joint {name!r} (our {ours}) is {j.type.name[6:].lower()}, not a hinge")
    joint_body[ours] = j.parent
  torso = ms.body(spec.torso)
  if torso is None:
    _fail(p, f"torso body {spec.torso!r} not found in {os.path.basename(spec.mjcf)}")
  if not any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in torso.joints):
    _fail(p, f"torso body {spec.torso!r} has no free joint")
  for leg, name in zip(robot.LEGS, spec.feet):
    g = ms.geom(name)
    if g is None:
      _fail(p, f"foot geom {name!r} (leg {leg}) not found in {os.path.basename(spec.mjcf)}")
    knee_body = joint_body[f"{leg}_knee"]
    if knee_body.name not in [b.name for b in _ancestors(g.parent)]:
      _fail(p, f"foot geom {name!r} (leg {leg}) is not below the {leg} knee joint "
               f"{spec.joints[robot.joint_index(f'{leg}_knee')]!r}")
  if ms.key(spec.keyframe) is None:
    _fail(p, f"keyframe {spec.keyframe!r} not found in {os.path.basename(spec.mjcf)}")
