"""The world built from a robot spec with `mujoco.MjSpec`; the user's MJCF is only read.

`build(spec)` parses the MJCF and edits the in-memory MjSpec:

* **actuators**: every actuator is deleted and 12 torque motors are added, one per joint, named
  after our joint names (`FR_abd`, ...), gear 1, no ctrl clamp: the environment's PD law (in
  JAX, every physics substep) computes the torque and clips it to the torque limit, so a fault
  masks torque exactly as on our own robot. Position servos of the model (gainprm = kp,
  biasprm = [0, -kp, -kv]) give the default PD gains (and forcerange the torque limit).
* **locks**: one joint equality per joint, `<ourjoint>_lock`, inactive, with our brake's
  solref/solimp (the environment switches it on per robot at a locking fault).
* **contacts**: only the four foot geoms collide, and only with the floor (foot conaffinity 1,
  floor contype 1, everything else 0; explicit contact pairs are dropped); `keep_collisions`
  in the spec keeps the model's own collision filters instead.
* **floor**: a plane `floor` is added when the worldbody has no plane geom (plus a tracking
  camera `track` when the model has none, for videos).
* **options** (MJX-friendly, ours): timestep from the spec (0.005 s), Newton solver with 4
  iterations and 8 line-search iterations, Euler integrator without Euler damping, pyramidal
  cones, impratio 1, no noslip.
* **meshes** whose file is missing on disk are dropped with the geoms that use them (visual
  meshes; primitives are enough to train and render); a foot that needs a missing mesh is an
  error.

`load(env_config)` is the one entry point of the environment and the native evaluator: our
packaged MJCF as is when `EnvConfig.robot` is None (bit-identical to before), else the built world.
"""
from __future__ import annotations

import dataclasses
import os
import xml.etree.ElementTree as ET
from typing import Dict, List, Optional, Tuple

import mujoco
import numpy as np

from mjx_quad.sim import robot, robot_spec
from mjx_quad.sim.robot_spec import RobotSpec

LOCK_SOLREF = (0.01, 1.0)                       # = models/quadruped.xml <default class="lock">
LOCK_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
OPTIONS = dict(iterations=4, ls_iterations=8, integrator=mujoco.mjtIntegrator.mjINT_EULER,
               solver=mujoco.mjtSolver.mjSOL_NEWTON, cone=mujoco.mjtCone.mjCONE_PYRAMIDAL,
               impratio=1.0, noslip_iterations=0)
SPEC_GAIN_FIELDS = ("kp", "kd", "torque_limit", "nominal_height")  # EnvConfig fields a spec sets


@dataclasses.dataclass(frozen=True)
class World:
  """A compiled world and what it was built from."""
  model: mujoco.MjModel
  spec: RobotSpec
  files: Dict[str, str]              # every file read: path relative to the spec's folder -> sha256
  dropped_meshes: Tuple[str, ...]    # mesh assets dropped because their file is missing
  model_gains: Dict[str, float]      # kp / kd / torque_limit read from the model's position servos
  floor_added: bool

  @property
  def gains(self) -> Dict[str, float]:
    """kp, kd, torque_limit, nominal_height the robot prescribes: the spec's, else its servos'."""
    out = dict(self.model_gains)
    for k in SPEC_GAIN_FIELDS:
      v = getattr(self.spec, k)
      if v is not None:
        out[k] = v
    if isinstance(out.get("torque_limit"), tuple):  # one per joint: EnvConfig.torque_limits
      out["torque_limits"] = out["torque_limit"]
      out["torque_limit"] = max(out["torque_limits"])
    return out


def _fail(spec: RobotSpec, msg: str):
  raise ValueError(f"robot {spec.name} ({spec.path}): {msg}")


def _rel(spec: RobotSpec, path: str) -> str:
  return os.path.relpath(path, spec.dir)


def _includes(xml_path: str, seen: Optional[set] = None) -> List[str]:
  """The MJCF's <include file=...> files, recursively (paths relative to the including file)."""
  seen = set() if seen is None else seen
  out = []
  try:
    root = ET.parse(xml_path).getroot()
  except (ET.ParseError, OSError):
    return out
  for el in root.iter("include"):
    f = el.get("file")
    if not f:
      continue
    p = os.path.normpath(os.path.join(os.path.dirname(xml_path), f))
    if p in seen or not os.path.isfile(p):
      continue
    seen.add(p)
    out.append(p)
    out += _includes(p, seen)
  return out


def _asset_path(ms: mujoco.MjSpec, sub: str, file: str) -> str:
  if os.path.isabs(file):
    return file
  base = ms.modelfiledir or ""
  return os.path.normpath(os.path.join(base, sub or "", file))


def _mesh_name(mesh) -> str:
  return mesh.name or os.path.splitext(os.path.basename(mesh.file))[0]


def _servo_gains(spec: RobotSpec, ms: mujoco.MjSpec) -> Dict[str, float]:
  """kp, kd (and torque_limit from forcerange) when every joint is driven by one position servo."""
  kp, kd, lim = [], [], []
  by_joint = {}
  for a in ms.actuators:
    if a.trntype == mujoco.mjtTrn.mjTRN_JOINT:
      by_joint.setdefault(a.target, []).append(a)
  for name in spec.joints:
    acts = by_joint.get(name, [])
    if len(acts) != 1:
      return {}
    a = acts[0]
    servo = (a.gaintype == mujoco.mjtGain.mjGAIN_FIXED and a.biastype == mujoco.mjtBias.mjBIAS_AFFINE
             and a.gainprm[0] > 0 and np.isclose(a.biasprm[1], -a.gainprm[0]) and a.biasprm[0] == 0)
    if not servo:
      return {}
    if a.biasprm[2] > 0:  # dampratio form: kv depends on the compiled inertia
      _fail(spec, f"actuator of joint {name!r} is a position servo with dampratio; give 'kd' in the spec")
    kp.append(float(a.gainprm[0]))
    kd.append(float(-a.biasprm[2]))
    if a.forcelimited != mujoco.mjtLimited.mjLIMITED_FALSE and a.forcerange[1] > a.forcerange[0]:
      lim.append(float(max(-a.forcerange[0], a.forcerange[1])))
  out = {}
  for key, vals in (("kp", kp), ("kd", kd)):
    if len(set(vals)) > 1 and getattr(spec, key) is None:
      _fail(spec, f"its position servos have different {key} per joint ({sorted(set(vals))}); "
                  f"give one {key!r} in the spec")
    out[key] = vals[0]
  if len(lim) == len(spec.joints):  # per joint where they differ (Menagerie's Go1: 23.7 / 35.55)
    out["torque_limit"] = lim[0] if len(set(lim)) == 1 else tuple(lim)
  return out


def build(spec: RobotSpec) -> World:
  """Parses the spec's MJCF and builds the training world (see the module docstring)."""
  ms = robot_spec.parse(spec)
  robot_spec.check_names(spec, ms)
  files = {_rel(spec, spec.path): robot_spec.file_sha256(spec.path),
           _rel(spec, spec.mjcf): robot_spec.file_sha256(spec.mjcf)}
  for p in _includes(spec.mjcf):
    files[_rel(spec, p)] = robot_spec.file_sha256(p)
  foot_names = set(spec.feet)

  # ----- missing meshes / textures / skins: dropped (meshes with the geoms that use them)
  dropped = []
  for mesh in list(ms.meshes):
    if not mesh.file:
      continue
    p = _asset_path(ms, ms.meshdir, mesh.file)
    if os.path.isfile(p):
      files[_rel(spec, p)] = robot_spec.file_sha256(p)
    else:
      dropped.append(_mesh_name(mesh))
  gone = set(dropped)
  for g in list(ms.geoms):
    if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname in gone:
      if g.name in foot_names:
        _fail(spec, f"foot geom {g.name!r} needs mesh {g.meshname!r}, whose file is missing")
      ms.delete(g)
  for mesh in list(ms.meshes):
    if _mesh_name(mesh) in gone:
      ms.delete(mesh)
  for tex in list(ms.textures):
    if tex.file:
      p = _asset_path(ms, ms.texturedir, tex.file)
      if os.path.isfile(p):
        files[_rel(spec, p)] = robot_spec.file_sha256(p)
      else:
        for mat in ms.materials:
          mat.textures = ["" if t == tex.name else t for t in mat.textures]
        ms.delete(tex)
  for skin in list(ms.skins):
    if skin.file and not os.path.isfile(_asset_path(ms, ms.meshdir, skin.file)):
      ms.delete(skin)
  for hf in list(ms.hfields):
    if hf.file:
      p = _asset_path(ms, ms.meshdir, hf.file)
      if not os.path.isfile(p):
        _fail(spec, f"height field file missing: {hf.file}")
      files[_rel(spec, p)] = robot_spec.file_sha256(p)

  # ----- actuators -> 12 torque motors driven by our PD law
  model_gains = _servo_gains(spec, ms)
  for a in list(ms.actuators):
    ms.delete(a)
  for ours, name in zip(robot.JOINT_NAMES, spec.joints):
    a = ms.add_actuator(name=ours, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    a.set_to_motor()
    a.gear = [1.0, 0, 0, 0, 0, 0]
    a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    a.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    a.actlimited = mujoco.mjtLimited.mjLIMITED_FALSE
  for key in ms.keys:
    key.ctrl = np.zeros(robot.NUM_JOINTS)
    key.act = np.zeros(0)

  # ----- locking-fault brakes
  lock_names = {f"{n}_lock" for n in robot.JOINT_NAMES}
  for e in list(ms.equalities):
    if e.name in lock_names:
      ms.delete(e)
  for ours, name in zip(robot.JOINT_NAMES, spec.joints):
    ms.add_equality(name=f"{ours}_lock", type=mujoco.mjtEq.mjEQ_JOINT, name1=name,
                    data=[0.0, 1.0] + [0.0] * 8 + [1.0, 0.0],
                    active=False, solref=list(LOCK_SOLREF), solimp=list(LOCK_SOLIMP))

  # ----- floor
  floors = [g for g in ms.worldbody.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
  floor_added = not floors
  if floor_added:
    tex = ms.add_texture(name="mjxq_grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.2, 0.3, 0.4],
                         rgb2=[0.3, 0.4, 0.5], width=512, height=512)
    mat = ms.add_material(name="mjxq_grid", texrepeat=[1, 1], texuniform=True, reflectance=0.1)
    mat.textures = ["" for _ in mat.textures]
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    floors = [ms.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                                    condim=3, material="mjxq_grid", contype=1, conaffinity=1)]
    if not ms.lights:
      ms.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
  if ms.camera("track") is None:
    ms.worldbody.add_camera(name="track", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
                            pos=[0.6, -1.6, 0.6], xyaxes=[0.94, 0.34, 0, -0.12, 0.33, 0.94])

  # ----- contacts: feet vs floor only
  if not spec.keep_collisions:
    floor_ids = {id(f) for f in floors}
    for p in list(ms.pairs):
      ms.delete(p)
    for g in ms.geoms:
      g.contype, g.conaffinity = 0, 0
    for f in floors:
      f.contype, f.conaffinity = 1, 0
    for name in spec.feet:
      g = ms.geom(name)
      g.contype, g.conaffinity = 0, 1
    del floor_ids

  # ----- MJX-friendly options
  opt = ms.option
  opt.timestep = spec.timestep
  for k, v in OPTIONS.items():
    setattr(opt, k, v)
  opt.disableflags = int(opt.disableflags) | int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)

  try:
    m = ms.compile()
  except Exception as e:
    _fail(spec, f"MuJoCo cannot compile the built world: {str(e).strip().splitlines()[0]}")
  key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, spec.keyframe)
  if m.key_qpos[key].shape[0] != m.nq:
    _fail(spec, f"keyframe {spec.keyframe!r} has {m.key_qpos[key].shape[0]} qpos, the model {m.nq}")
  torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.torso)
  jnt = m.body_jntadr[torso]
  if m.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE or m.jnt_qposadr[jnt] != 0:
    _fail(spec, f"the free joint of torso {spec.torso!r} must be the model's first joint (qpos[0:7])")
  return World(model=m, spec=spec, files=files, dropped_meshes=tuple(dropped),
               model_gains=model_gains, floor_added=floor_added)


def effective_config(config, w: Optional[World]):
  """The EnvConfig the robot prescribes: kp, kd, torque_limit and nominal_height come from the
  world (spec, else the model's servos) where the config keeps our dataclass defaults; a value the
  user set explicitly (different from our default) wins. Unchanged without a robot spec."""
  if w is None:
    return config
  fields = {f.name: f.default for f in dataclasses.fields(config)}
  kw = {k: v for k, v in w.gains.items() if getattr(config, k) == fields[k] and v != fields[k]}
  return dataclasses.replace(config, **kw) if kw else config


def load(config) -> Tuple[mujoco.MjModel, robot.RobotInfo, Optional[World]]:
  """(MjModel, RobotInfo, World or None) for an EnvConfig: our packaged MJCF as is when
  `config.robot` is None, else the world built from the robot spec."""
  if getattr(config, "robot", None) is None:
    m = robot.load_model(config.model_path)
    return m, robot.resolve(m, config.model_path), None
  w = build(robot_spec.load(config.robot))
  return w.model, robot.resolve(w.model, w.spec.mjcf, spec=w.spec), w
