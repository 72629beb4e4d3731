"""A robot's identity: what makes it this robot, recorded with a policy and compared before an eval.

`identity(config)` is the robot spec's fields (no paths) and the sha256 of every file its world
(mjx_quad/sim/world.py) read; mjx_quad/deploy/export.py writes it into policy.json, and eval.py refuses a
policy on a robot whose identity differs from the recorded one (`same_robot`, mjx_quad/evaluate/rollout_mjx.py).
"""
from __future__ import annotations

import os
from typing import Any, Dict, Optional, Tuple

from mjx_quad.sim import robot, robot_spec
from mjx_quad.sim.world import World, build


def identity(config, w: Optional[World] = None) -> Dict[str, Any]:
  """What makes a robot this robot (recorded in policy.json, compared by eval.py): the spec's
  fields (no paths) and the sha256 of every file read. Our robot without a spec has the default
  spec's fields and its MJCF's hash. w: the config's built world, if at hand."""
  if getattr(config, "robot", None) is None:
    path = config.model_path or robot.DEFAULT_MODEL
    sem = robot_spec.load(robot_spec.DEFAULT_SPEC, check_model=False).semantic()
    return {"spec": None, **sem, "mjcf_sha256": robot_spec.file_sha256(path),
            "files": {os.path.basename(path): robot_spec.file_sha256(path)}}
  w = w or build(robot_spec.load(config.robot))
  return {"spec": config.robot, **w.spec.semantic(),
          "mjcf_sha256": robot_spec.file_sha256(w.spec.mjcf), "files": dict(w.files),
          "dropped_meshes": list(w.dropped_meshes)}


def same_robot(a: Dict[str, Any], b: Dict[str, Any]) -> Tuple[bool, str]:
  """(equal, what differs) of two identities: spec fields and MJCF/asset hashes (the spec file's
  own bytes and its path may differ)."""
  keys = ("joints", "torso", "feet", "keyframe", "nominal_height", "kp", "kd", "torque_limit",
          "timestep", "keep_collisions", "mjcf_sha256")
  for k in keys:
    if a.get(k) != b.get(k):
      return False, ("MJCF file (sha256)" if k == "mjcf_sha256" else k)
  fa = {k: v for k, v in (a.get("files") or {}).items() if not k.endswith(".json")}
  fb = {k: v for k, v in (b.get("files") or {}).items() if not k.endswith(".json")}
  if a.get("spec") is not None and b.get("spec") is not None and fa != fb:
    diff = sorted(set(fa.items()) ^ set(fb.items()))
    return False, f"file {diff[0][0]}"
  return True, ""
