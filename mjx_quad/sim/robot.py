"""The robot as data: names, ids, nominal pose and limits, read from the MJCF.

Nothing here is a hard-coded integer id: every index is resolved by name from
the compiled `mujoco.MjModel`, so a different robot with the same joint names
(or a different `JOINT_NAMES` map) works unchanged.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
from typing import Optional, Tuple

import mujoco
import numpy as np

LEGS: Tuple[str, ...] = ("FR", "FL", "RR", "RL")
JOINT_KINDS: Tuple[str, ...] = ("abd", "hip", "knee")
JOINT_NAMES: Tuple[str, ...] = tuple(f"{leg}_{kind}" for leg in LEGS for kind in JOINT_KINDS)
NUM_JOINTS = len(JOINT_NAMES)
TORSO_BODY = "torso"
FOOT_GEOMS: Tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEGS)
HOME_KEY = "home"

MODEL_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "models")
DEFAULT_MODEL = os.path.join(MODEL_DIR, "quadruped.xml")


def joint_index(name: str) -> int:
  """Index 0..11 of a joint name; a clear error names the bad value."""
  try:
    return JOINT_NAMES.index(name)
  except ValueError:
    raise ValueError(
        f"unknown joint {name!r}; expected one of {', '.join(JOINT_NAMES)}") from None


def file_sha256(path: str) -> str:
  with open(path, "rb") as f:
    return hashlib.sha256(f.read()).hexdigest()


@dataclasses.dataclass(frozen=True)
class RobotInfo:
  """Indices and nominal values resolved from a compiled model (numpy, host side)."""
  model_path: str
  model_sha256: str
  qpos_adr: np.ndarray      # [12] qpos address of each joint, JOINT_NAMES order
  dof_adr: np.ndarray       # [12] qvel/dof address of each joint
  actuator_id: np.ndarray   # [12] actuator driving each joint
  lock_eq_id: np.ndarray    # [12] equality constraint that locks each joint
  torso_id: int
  foot_geom_id: np.ndarray  # [4]
  home_qpos: np.ndarray     # [nq] from the 'home' keyframe
  home_joints: np.ndarray   # [12]
  joint_range: np.ndarray   # [12, 2] physical limits (rad)
  physics_dt: float
  total_mass: float
  # the model's own names (a robot spec maps them onto ours); defaults: our robot's
  joint_names: Tuple[str, ...] = JOINT_NAMES  # [12] model joint names, JOINT_NAMES order
  torso_name: str = TORSO_BODY
  home_key: str = HOME_KEY
  home_key_id: int = 0

  @property
  def nq(self) -> int:
    return int(self.home_qpos.shape[0])


def _id(m: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
  i = mujoco.mj_name2id(m, obj, name)
  if i < 0:
    raise ValueError(f"model has no {obj.name[6:].lower()} named {name!r}")
  return i


def load_model(path: Optional[str] = None) -> mujoco.MjModel:
  path = path or DEFAULT_MODEL
  if not os.path.exists(path):
    raise FileNotFoundError(f"model file not found: {path!r}")
  return mujoco.MjModel.from_xml_path(path)


def resolve(m: mujoco.MjModel, path: Optional[str] = None, spec=None) -> RobotInfo:
  """Resolves every id the environment needs by name.

  spec: a `robot_spec.RobotSpec` naming the model's joints, torso, feet and keyframe (None: our
  robot's names). Locks are always `<ourjoint>_lock` (`world.build` adds them so)."""
  path = path or DEFAULT_MODEL
  names = tuple(spec.joints) if spec is not None else JOINT_NAMES
  torso_name = spec.torso if spec is not None else TORSO_BODY
  feet = tuple(spec.feet) if spec is not None else FOOT_GEOMS
  home_key = spec.keyframe if spec is not None else HOME_KEY
  jid = [_id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
  for n, j in zip(names, jid):
    if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
      raise ValueError(f"joint {n!r} must be a hinge")
  act = []
  for n, j in zip(names, jid):
    ids = [a for a in range(m.nu) if m.actuator_trnid[a, 0] == j
           and m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT]
    if len(ids) != 1:
      raise ValueError(f"joint {n!r} needs exactly one actuator, found {len(ids)}")
    act.append(ids[0])
  eq = [_id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"{n}_lock") for n in JOINT_NAMES]
  key = _id(m, mujoco.mjtObj.mjOBJ_KEY, home_key)
  qadr = m.jnt_qposadr[jid]
  torso = _id(m, mujoco.mjtObj.mjOBJ_BODY, torso_name)
  return RobotInfo(
      model_path=os.path.abspath(path),
      model_sha256=file_sha256(path),
      qpos_adr=np.asarray(qadr, np.int32),
      dof_adr=np.asarray(m.jnt_dofadr[jid], np.int32),
      actuator_id=np.asarray(act, np.int32),
      lock_eq_id=np.asarray(eq, np.int32),
      torso_id=torso,
      foot_geom_id=np.asarray([_id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in feet], np.int32),
      home_qpos=np.array(m.key_qpos[key], np.float64),
      home_joints=np.array(m.key_qpos[key][qadr], np.float64),
      joint_range=np.array(m.jnt_range[jid], np.float64),
      physics_dt=float(m.opt.timestep),
      total_mass=float(m.body_subtreemass[torso]),
      joint_names=names,
      torso_name=torso_name,
      home_key=home_key,
      home_key_id=int(key),
  )
