"""What the deploy Controller reads from policy.json before it runs: the observation layout (`plan`:
each term's slice and scale, the base terms a history stacks, the history's steps) and the joint
order between the robot SDK and the policy (`joint_order`), each checked with a one-line
`ControllerError`. Numpy only."""
from __future__ import annotations

from typing import Dict, NamedTuple, Optional, Sequence, Tuple

import numpy as np

BASE_TERMS = ("gravity", "ang_vel", "joint_pos", "joint_vel", "prev_action", "lin_vel_body", "heading")
FLAG_TERMS = ("fault_free", "fault_locked")


class ControllerError(ValueError):
  """A policy the controller cannot run, or a sensor reading it refuses (one-line message)."""


class Plan(NamedTuple):
  """The observation layout of a policy, as the Controller builds it."""
  size: int
  terms: Dict[str, slice]
  scale: Dict[str, float]
  base_size: int
  history_steps: int


def joint_order(given: Optional[Sequence[str]], policy: Tuple[str, ...],
                model: Tuple[str, ...]) -> Tuple[Tuple[str, ...], np.ndarray]:
  """(SDK names, idx) with x_policy = x_sdk[idx]; the SDK names are policy.json's action joints
  or the robot model's joint names, in any order."""
  if given is None:
    return policy, np.arange(len(policy))
  if isinstance(given, str):
    raise ControllerError("joint_names must be a sequence of joint names, got one string")
  given = tuple(str(n) for n in given)
  dup = sorted({n for n in given if given.count(n) > 1})
  if dup:
    raise ControllerError(f"joint_names repeats {', '.join(dup)}")
  for names in (policy, model):
    if set(given) == set(names) and len(given) == len(names):
      return given, np.asarray([given.index(n) for n in names])
  ref = policy if len(set(given) & set(policy)) >= len(set(given) & set(model)) else model
  missing = [n for n in ref if n not in given]
  unknown = [n for n in given if n not in ref]
  raise ControllerError(f"joint_names do not match policy.json's joints: missing {missing or 'none'}, "
                        f"unknown {unknown or 'none'} (policy.json: {', '.join(ref)})")


def per_joint(name: str, value, n: int) -> np.ndarray:
  a = np.asarray(value, np.float64)
  if a.ndim == 0:
    a = np.full(n, float(a))
  if a.shape != (n,) or not np.all(np.isfinite(a)):
    raise ControllerError(f"policy.json action.{name} must be a number or {n} finite numbers, got {value!r}")
  return a


def plan(obs_meta: dict, n: int) -> Plan:
  """policy.json's `observation` -> its Plan, for n joints; ControllerError on a term the Controller
  cannot build, a gap or an overlap, a wrong size, a missing onboard term or a bad history."""
  sizes = dict(gravity=3, ang_vel=3, joint_pos=n, joint_vel=n, prev_action=n, lin_vel_body=3, heading=2,
               fault_free=n, fault_locked=n, odometry=2, command=3)
  listed = sorted(obs_meta["terms"], key=lambda t: t["offset"])
  obs_size = int(obs_meta["size"])
  terms: Dict[str, slice] = {}
  scale: Dict[str, float] = {}
  offset, base = 0, None
  for t in listed:
    name, size = t["name"], int(t["size"])
    if name not in sizes and name != "history":
      raise ControllerError(
          f"policy observation term {name!r} ({t.get('source', '?')}) has no onboard sensor: the "
          f"Controller cannot build it (a privileged policy; train one with --obs onboard)")
    if name in terms:
      raise ControllerError(f"policy observation term {name!r} appears twice")
    if int(t["offset"]) != offset:
      raise ControllerError(f"policy observation term {name!r} is at offset {t['offset']}, expected {offset}")
    if name not in BASE_TERMS and base is None:
      base = offset
    elif name in BASE_TERMS and base is not None:
      raise ControllerError(f"policy observation term {name!r} comes after the base terms")
    if name in sizes and size != sizes[name]:
      raise ControllerError(f"policy observation term {name!r} has size {size}, expected {sizes[name]}")
    terms[name] = slice(offset, offset + size)
    scale[name] = float(t.get("scale", 1.0))
    offset += size
  if offset != obs_size:
    raise ControllerError(f"policy observation terms cover {offset} numbers, policy.json's size is {obs_size}")
  base_size = offset if base is None else base
  for need in ("gravity", "ang_vel", "joint_pos", "joint_vel", "prev_action"):
    if need not in terms:
      raise ControllerError(f"policy observation lacks the onboard term {need!r}: not an onboard policy")
  if ("fault_free" in terms) != ("fault_locked" in terms):
    raise ControllerError("policy observation has only one of fault_free / fault_locked")
  history_steps = 0
  if "history" in terms:
    size = terms["history"].stop - terms["history"].start
    steps = int((obs_meta.get("history") or {}).get("steps") or 0)
    if steps < 1 or size != steps * base_size:
      raise ControllerError(f"policy history term has size {size}, expected history.steps ({steps}) "
                            f"x base size ({base_size})")
    history_steps = steps
  if "odometry" in terms and "lin_vel_body" not in terms:
    raise ControllerError("policy observes the odometry but not the body velocity it integrates")
  return Plan(obs_size, terms, scale, base_size, history_steps)
