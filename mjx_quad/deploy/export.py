"""Portable policy export and numpy-only inference.

A policy directory holds:
  actor.npz     the actor's weights: layer{i}_kernel [in, out], layer{i}_bias [out]
                (plain arrays, loaded with allow_pickle=False)
  policy.json   everything a robot computer needs: network shapes and activations,
                the observation layout (name, offset, size, scale, MuJoCo source, and the
                MJCF sensor that gives each term on a robot),
                normaliser statistics, the action -> joint target / torque mapping,
                control period, model file hash, training config, fault scenario.

  actor.onnx    the same function (normaliser included) as an ONNX graph, written when the
                `onnx` package is installed (built node by node with onnx.helper: MatMul, Add,
                Relu, Tanh; input "obs" [batch, D] float32, output "action" [batch, 12])

`load_policy(path)` imports numpy only (never jax), so it runs on a robot.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from typing import Any, Dict, Optional

import numpy as np

from mjx_quad.config_json import to_jsonable

FORMAT = "mjx_quad.policy/1"
ACTIVATIONS = {
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "linear": lambda x: x,
}


class PolicyError(ValueError):
  """A policy directory that is missing, corrupt or of an unknown format."""


def atomic_write_dir(final: str, write_fn) -> None:
  """Writes a directory atomically: into a temp sibling, then renames over `final`."""
  parent = os.path.dirname(os.path.abspath(final))
  os.makedirs(parent, exist_ok=True)
  tmp = tempfile.mkdtemp(prefix=".tmp-" + os.path.basename(final), dir=parent)
  try:
    write_fn(tmp)
    old = None
    if os.path.exists(final):
      old = final + ".old"
      if os.path.exists(old):
        shutil.rmtree(old)
      os.rename(final, old)
    os.rename(tmp, final)
    if old:
      shutil.rmtree(old)
  except BaseException:
    shutil.rmtree(tmp, ignore_errors=True)
    raise


def actor_layers(actor_params) -> list:
  """[(kernel, bias), ...] in forward order from flax params {'params': {'Dense_i': ...}}."""
  p = actor_params["params"] if "params" in actor_params else actor_params
  names = sorted(p, key=lambda n: int(n.split("_")[-1]))
  return [(np.asarray(p[n]["kernel"], np.float32), np.asarray(p[n]["bias"], np.float32))
          for n in names]


def save_policy(path: str, actor_params, *, env, obs_stats=None, train_config=None,
                td3_config=None, extra: Optional[Dict[str, Any]] = None) -> None:
  """Exports the actor and its metadata to `path` (atomically)."""
  layers = actor_layers(actor_params)
  cfg = env.config
  from mjx_quad.sim import observation  # numpy only
  layout, offset = [], 0
  for name, size, scale, source in env.actor_obs_layout():  # an asymmetric critic's term stays out
    # sensor: the MJCF sensor that gives the term on a robot (None: the controller's own state or
    # a privileged term); policies written before it lack the key and load the same
    layout.append({"name": name, "offset": offset, "size": size, "scale": scale, "source": source,
                   "sensor": observation.SENSORS.get(name)})
    offset += size
  base = observation.base_size(cfg)
  if layers[0][0].shape[0] != offset:
    raise ValueError(f"actor input {layers[0][0].shape[0]} != observation size {offset}")
  normalizer = None
  if obs_stats is not None:
    var = np.asarray(obs_stats.var, np.float64)[..., :offset]  # the actor's part of the obs
    normalizer = {"mean": np.asarray(obs_stats.mean, np.float64)[..., :offset].tolist(),
                  "std": np.sqrt(var + 1e-8).tolist(), "clip": 10.0,
                  "formula": "clip((obs - mean) / std, -clip, clip)"}
  r = env.robot
  meta = {
      "format": FORMAT,
      "network": {
          "type": "mlp",
          "input_size": offset,
          "layers": [{"in": int(k.shape[0]), "out": int(k.shape[1]),
                      "activation": "tanh" if i == len(layers) - 1 else "relu",
                      "kernel": f"layer{i}_kernel", "bias": f"layer{i}_bias"}
                     for i, (k, _) in enumerate(layers)],
          "formula": "x = act(x @ kernel + bias) per layer",
      },
      "observation": {"size": offset, "terms": layout, "normalizer": normalizer,
                      "history": ({"steps": cfg.history, "base_size": base, "order": "newest first",
                                   "before_first_step": "zeros",
                                   "entry": f"obs[0:{base}] ({layout[0]['name']} .. "
                                            f"{_last_base_term(layout, base)}) of that step"}
                                  if cfg.history else None),
                      "notes": "qpos/qvel of mujoco.MjData; free joint first (qpos[0:7], qvel[0:6]); "
                               "joints in 'action.joints' order; fault flags are 1.0 when the fault "
                               "is active at data.time"},
      "action": {
          "size": len(layers[-1][1]), "range": [-1.0, 1.0],
          "joints": list(_joint_names()),
          "mode": cfg.control_mode,
          "home_joints": np.asarray(r.home_joints).tolist(),
          "target_range_rad": float(np.deg2rad(cfg.action_range_deg)),
          "kp": cfg.kp, "kd": cfg.kd,
          # one number, or one per joint (action.joints order) where the robot's limits differ
          "torque_limit": list(cfg.torque_limits) if cfg.torque_limits else cfg.torque_limit,
          "torque_speed": list(cfg.torque_speed) if cfg.torque_speed else None,
          "pd_formula": "tau = clip(kp*(home + a*target_range - q) - kd*dq, -limit, limit), "
                        "every physics step; with torque_speed (w_knee, w_max): limit * "
                        "clip((w_max - |dq|) / (w_max - w_knee), 0, 1)",
          "torque_formula": "tau = a * torque_limit",
      },
      "control_dt": cfg.control_dt,
      "physics_dt": r.physics_dt,
      "model": {"file": os.path.basename(r.model_path), "sha256": r.model_sha256},
      # the robot spec (None = our robot) with its fields and the sha256 of every file it read;
      # eval.py refuses this policy on a robot whose identity differs (mjx_quad.sim.robot_identity.same_robot)
      "robot": _robot_identity(env),
      "env_config": to_jsonable(cfg),
      "fault": cfg.fault,
      "train_config": to_jsonable(train_config),
      "td3_config": to_jsonable(td3_config),
  }
  if extra:
    meta.update(to_jsonable(extra))

  def write(tmp):
    arrays = {}
    for i, (k, b) in enumerate(layers):
      arrays[f"layer{i}_kernel"] = k
      arrays[f"layer{i}_bias"] = b
    np.savez(os.path.join(tmp, "actor.npz"), **arrays)
    with open(os.path.join(tmp, "policy.json"), "w") as f:
      json.dump(meta, f, indent=1)
    try:
      import onnx  # optional
    except ImportError:
      return
    save_onnx(os.path.join(tmp, "actor.onnx"), Policy(meta, layers))

  atomic_write_dir(path, write)


def save_onnx(path: str, policy: "Policy") -> None:
  """Writes `policy` (normaliser + MLP) as an ONNX model: obs [batch, D] -> action [batch, A]."""
  import onnx
  from onnx import TensorProto, helper, numpy_helper

  nodes, inits = [], []
  x = "obs"
  if policy._mean is not None:
    inits += [numpy_helper.from_array(policy._mean, "obs_mean"),
              numpy_helper.from_array(policy._std, "obs_std"),
              numpy_helper.from_array(np.float32(-policy._clip), "clip_lo"),
              numpy_helper.from_array(np.float32(policy._clip), "clip_hi")]
    nodes += [helper.make_node("Sub", [x, "obs_mean"], ["centred"]),
              helper.make_node("Div", ["centred", "obs_std"], ["scaled"]),
              helper.make_node("Clip", ["scaled", "clip_lo", "clip_hi"], ["normed"])]
    x = "normed"
  for i, ((k, b), spec) in enumerate(zip(policy.layers, policy.meta["network"]["layers"])):
    inits += [numpy_helper.from_array(k, f"layer{i}_kernel"), numpy_helper.from_array(b, f"layer{i}_bias")]
    nodes += [helper.make_node("MatMul", [x, f"layer{i}_kernel"], [f"mm{i}"]),
              helper.make_node("Add", [f"mm{i}", f"layer{i}_bias"], [f"pre{i}"])]
    out = "action" if i == len(policy.layers) - 1 else f"h{i}"
    act = {"relu": "Relu", "tanh": "Tanh", "linear": "Identity"}[spec["activation"]]
    nodes.append(helper.make_node(act, [f"pre{i}"], [out]))
    x = out
  graph = helper.make_graph(
      nodes, "mjx_quad_actor",
      [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", policy.obs_size])],
      [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", policy.layers[-1][1].shape[0]])],
      inits)
  model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)],
                            producer_name="mjx_quad")
  model.ir_version = 8  # readable by onnxruntime >= 1.14
  onnx.checker.check_model(model)
  onnx.save(model, path)


def _last_base_term(layout: list, base: int) -> str:
  return [t["name"] for t in layout if t["offset"] + t["size"] <= base][-1]


def _robot_identity(env) -> dict:
  from mjx_quad.sim import robot_identity  # mujoco only, not jax
  ident = robot_identity.identity(env.config, getattr(env, "world", None))
  ident["model_joints"] = list(getattr(env.robot, "joint_names", _joint_names()))
  return ident


def _joint_names():
  from mjx_quad.sim.robot import JOINT_NAMES  # robot.py needs mujoco only, not jax
  return JOINT_NAMES


class Policy:
  """obs [..., D] (raw, as documented in policy.json) -> action [..., 12] in [-1, 1]. Numpy only."""

  def __init__(self, meta: dict, layers: list):
    self.meta = meta
    self.layers = layers
    norm = meta["observation"].get("normalizer")
    self._mean = np.asarray(norm["mean"], np.float32) if norm else None
    self._std = np.asarray(norm["std"], np.float32) if norm else None
    self._clip = float(norm["clip"]) if norm else None
    self.obs_size = int(meta["observation"]["size"])

  def __call__(self, obs) -> np.ndarray:
    x = np.asarray(obs, np.float32)
    if x.shape[-1] != self.obs_size:
      raise ValueError(f"observation must have last dimension {self.obs_size}, got shape {x.shape}")
    if self._mean is not None:
      x = np.clip((x - self._mean) / self._std, -self._clip, self._clip)
    for (k, b), spec in zip(self.layers, self.meta["network"]["layers"]):
      x = ACTIVATIONS[spec["activation"]](x @ k + b)
    return x


def load_policy(path: str) -> Policy:
  """Loads a policy directory written by `save_policy`; clear errors on bad input."""
  meta_path = os.path.join(path, "policy.json")
  npz_path = os.path.join(path, "actor.npz")
  if not os.path.isdir(path):
    raise PolicyError(f"policy directory not found: {path!r}")
  for p in (meta_path, npz_path):
    if not os.path.isfile(p):
      raise PolicyError(f"policy directory {path!r} lacks {os.path.basename(p)}")
  try:
    with open(meta_path) as f:
      meta = json.load(f)
  except (json.JSONDecodeError, UnicodeDecodeError) as e:
    raise PolicyError(f"corrupt policy.json in {path!r}: {e}") from None
  if not isinstance(meta, dict) or meta.get("format") != FORMAT:
    raise PolicyError(f"{meta_path!r} is not a {FORMAT} file (format={meta.get('format') if isinstance(meta, dict) else None!r})")
  try:
    with np.load(npz_path, allow_pickle=False) as z:
      arrays = {k: z[k] for k in z.files}
  except Exception as e:  # zipfile.BadZipFile, ValueError, OSError
    raise PolicyError(f"corrupt actor.npz in {path!r}: {e}") from None
  layers = []
  prev = meta["network"]["input_size"]
  for spec in meta["network"]["layers"]:
    try:
      k, b = arrays[spec["kernel"]], arrays[spec["bias"]]
    except KeyError as e:
      raise PolicyError(f"actor.npz in {path!r} lacks array {e.args[0]!r}") from None
    if k.shape != (prev, spec["out"]) or b.shape != (spec["out"],) or spec["activation"] not in ACTIVATIONS:
      raise PolicyError(f"actor.npz in {path!r}: layer {spec['kernel']} has shape {k.shape}, "
                        f"expected {(prev, spec['out'])}")
    layers.append((k.astype(np.float32), b.astype(np.float32)))
    prev = spec["out"]
  return Policy(meta, layers)
