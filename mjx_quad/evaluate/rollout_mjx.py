"""A policy for JAX and its MJX rollout: policy.json + actor.npz loaded, the actor in jnp ops,
one robot per (start key, FaultState) pair, the whole episode one jitted `lax.scan`.

* `load` / `check_robot`: an exported policy with the EnvConfig it was trained with, on its own
  robot (a `LoadedPolicy`, also the input of the native backend, `eval_native`).
* `jax_actor` (+ `actor_params`, `activations`): the numpy `Policy` re-created from actor.npz as
  jnp ops, equal to it to float32 rounding.
* `rollout_mjx`: `QuadrupedEnv` (EnvConfig from policy.json's `env_config`, fault 'none':
  FaultStates are passed to reset per robot, so one compiled rollout serves any mix of faults)
  vmapped over robots; returns the trajectory dict of `eval_metrics`. Envs and compiled
  rollouts are cached per process.

No jax at import time (jax is imported inside the functions that need it).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Dict, Optional, Tuple

import numpy as np

from mjx_quad.deploy import export
from mjx_quad.config import DRConfig, EnvConfig
from mjx_quad.config_json import env_config_from_dict
from mjx_quad.evaluate import perturb
from mjx_quad.evaluate.metrics import finish_trajectory
from mjx_quad.deploy.export import PolicyError


@dataclasses.dataclass
class LoadedPolicy:
  path: str
  policy: export.Policy
  meta: dict
  env_config: EnvConfig

  @property
  def control_dt(self) -> float:
    return float(self.meta["control_dt"])


def load(path: str) -> LoadedPolicy:
  """load_policy + the EnvConfig it was trained with; PolicyError on anything unusable."""
  pol = export.load_policy(path)
  meta = pol.meta
  try:
    cfg = env_config_from_dict(meta["env_config"])
    for k in ("control_dt", "physics_dt"):
      float(meta[k])
    for k in ("joints", "mode", "home_joints", "target_range_rad", "kp", "kd", "torque_limit"):
      meta["action"][k]
    size = sum(int(t["size"]) for t in meta["observation"]["terms"])
  except (KeyError, TypeError, ValueError) as e:
    raise PolicyError(f"policy.json in {path!r} lacks or has a bad field: {type(e).__name__} {e}") from None
  if size != pol.obs_size:
    raise PolicyError(f"policy.json in {path!r}: observation terms add up to {size}, not {pol.obs_size}")
  return LoadedPolicy(path=path, policy=pol, meta=meta, env_config=cfg)


def check_robot(lp: LoadedPolicy, robot_path: Optional[str] = None) -> LoadedPolicy:
  """The policy on its own robot, or on `robot_path` if that is the same robot; PolicyError (one
  line) when the robot differs: another spec, or files changed since the policy was exported.

  The policy's robot is policy.json's `robot` record (older policies: our robot, model hash from
  `model`). A `robot_path` equal to the policy's robot replaces its spec path (a copied spec)."""
  from mjx_quad.sim import robot_identity
  rec = lp.meta.get("robot")
  if rec is None:  # exported before robot specs: our own robot
    if robot_path is None:
      return lp
    rec = dict(robot_identity.identity(dataclasses.replace(lp.env_config, robot=None)),
               mjcf_sha256=(lp.meta.get("model") or {}).get("sha256"))
  cfg = lp.env_config if robot_path is None else dataclasses.replace(
      lp.env_config, robot=robot_path, model_path=None)
  try:
    now = robot_identity.identity(cfg)
  except (ValueError, OSError) as e:
    raise PolicyError(f"policy {lp.path!r}: its robot cannot be loaded: {str(e).splitlines()[0]}") from None
  same, what = robot_identity.same_robot(rec, now)
  if not same:
    trained = rec.get("spec") or "our robot (models/quadruped.xml)"
    if robot_path is None:
      raise PolicyError(f"policy {lp.path!r} was trained on robot {rec.get('name')!r} ({trained}), "
                        f"whose {what} has changed since")
    raise PolicyError(f"policy {lp.path!r} was trained on robot {rec.get('name')!r} ({trained}), "
                      f"not on {now.get('name')!r} ({robot_path}): {what} differs")
  if robot_path is None or cfg.robot == lp.env_config.robot:
    return lp
  meta = dict(lp.meta, env_config=dict(lp.meta["env_config"], robot=robot_path, model_path=None))
  return dataclasses.replace(lp, meta=meta, env_config=cfg)


def actor_params(pol: export.Policy) -> Dict[str, Any]:
  """The numpy Policy's arrays (float32, as `export.Policy` casts them) as a pytree for `jax_actor`."""
  norm = pol.meta["observation"].get("normalizer")
  return {
      "mean": np.asarray(norm["mean"], np.float32) if norm else np.zeros(pol.obs_size, np.float32),
      "std": np.asarray(norm["std"], np.float32) if norm else np.ones(pol.obs_size, np.float32),
      "clip": np.float32(norm["clip"] if norm else np.inf),
      "kernels": [k for k, _ in pol.layers],
      "biases": [b for _, b in pol.layers],
  }


def jax_actor(activations: Tuple[str, ...]):
  """(params, obs [..., D]) -> action, the numpy Policy written in jnp ops."""
  import jax
  import jax.numpy as jnp
  acts = {"relu": lambda x: jnp.maximum(x, 0.0), "tanh": jnp.tanh, "linear": lambda x: x}

  def apply(params, obs):
    x = jnp.clip((obs.astype(jnp.float32) - params["mean"]) / params["std"], -params["clip"], params["clip"])
    for k, b, a in zip(params["kernels"], params["biases"], activations):
      # full float32 matmuls (GPUs default to TF32, ~1e-3 off the numpy Policy)
      x = acts[a](jnp.matmul(x, k, precision=jax.lax.Precision.HIGHEST) + b)
    return x

  return apply


def activations(pol: export.Policy) -> Tuple[str, ...]:
  return tuple(spec["activation"] for spec in pol.meta["network"]["layers"])


def eval_env_config(lp: LoadedPolicy, init_noise: Optional[float] = None,
                    dr: Optional[DRConfig] = None) -> EnvConfig:
  """The policy's EnvConfig with the fault handled per robot ('none' here; FaultStates are passed
  explicitly to reset, so one compiled rollout serves every fault), on MJX's JAX implementation
  (whatever `impl` the policy trained with: evals compare like with like, and need no warp), on
  nominal physics: the training's domain randomization is off unless `dr` names a (fixed) draw; a
  policy that follows velocity commands walks its schedule, else straight ahead at target_speed."""
  from mjx_quad.sim import commands
  kw = {"fault": "none", "impl": "jax", "dr": DRConfig() if dr is None else dr, "critic_obs": "same"}
  if init_noise is not None:
    kw["init_noise"] = float(init_noise)
  return commands.straight_ahead(dataclasses.replace(lp.env_config, **kw))


_ENVS: Dict[Any, Any] = {}
_ROLLOUTS: Dict[Any, Any] = {}


def get_env(cfg: EnvConfig):
  """One QuadrupedEnv per EnvConfig per process (its compiled rollouts are cached with it)."""
  from mjx_quad.sim.env import QuadrupedEnv
  if cfg not in _ENVS:
    _ENVS[cfg] = QuadrupedEnv(cfg)
  return _ENVS[cfg]


def _check_layout(env, lp: LoadedPolicy) -> None:
  got = [(n, int(s), float(sc), src) for n, s, sc, src in env.obs_layout()]
  want = [(t["name"], int(t["size"]), float(t["scale"]), t.get("source"))
          for t in lp.meta["observation"]["terms"]]
  if got != want:
    raise PolicyError(f"policy {lp.path!r}: observation terms {want} do not match the environment's {got}")


def _mjx_rollout_fn(env, steps: int, acts: Tuple[str, ...], push_times: bool = False):
  """jit((params, keys [B], FaultState [B], first push times [B] or None) -> trajectory dict
  [B, T+1, ...]), cached. With push_times, each robot's first kick is due at its time (the
  DR draw's push_t replaced after reset)."""
  key = (env.config, steps, acts, push_times)
  if key in _ROLLOUTS:
    return _ROLLOUTS[key]
  import jax
  import jax.numpy as jnp
  from mujoco import mjx
  from mjx_quad.sim import randomize
  actor = jax_actor(acts)
  torso = env.robot.torso_id
  qadr = jnp.asarray(env.robot.qpos_adr)
  dadr = jnp.asarray(env.robot.dof_adr)

  def com_of(d, dr=None):  # under a DR draw, the robot's own masses and COM offset
    m = env.mjx_model if dr is None else randomize.model(env.mjx_model, dr, torso, dadr)
    d = mjx.com_pos(m, mjx.kinematics(m, d))
    return d.subtree_com[torso]

  def sample(state, fell):
    d = state.pipeline_state
    com = jax.vmap(com_of)(d, state.info["dr"]) if "dr" in state.info else jax.vmap(com_of)(d)
    return {"qpos": d.qpos, "qvel": d.qvel, "com": com, "fell": fell}

  def run(params, keys, fault, push_t=None):
    state = jax.vmap(env.reset)(keys, fault)
    if push_t is not None:
      state = state.replace(info=dict(state.info, dr=dict(state.info["dr"], push_t=push_t)))
    s0 = sample(state, jnp.zeros(keys.shape[0], bool))

    def body(state, _):
      a = actor(params, state.obs)
      nxt = jax.vmap(env.step)(state, a)
      fell = (nxt.metrics["fell"] > 0) | (nxt.metrics["nonfinite"] > 0)
      rec = sample(nxt, fell)
      rec["action"] = a
      return nxt, rec

    _, recs = jax.lax.scan(body, state, None, length=steps)
    out = {k: jnp.concatenate([s0[k][None], recs[k]], 0) for k in s0}
    out["action"] = recs["action"]
    out = {k: jnp.swapaxes(v, 0, 1) for k, v in out.items()}  # [B, T(+1), ...]
    out["joint_pos"] = out["qpos"][..., qadr]
    out["joint_vel"] = out["qvel"][..., dadr]
    return out

  fn = jax.jit(run)
  _ROLLOUTS[key] = fn
  return fn


def rollout_mjx(lp: LoadedPolicy, keys: np.ndarray, fault, steps: int,
                init_noise: Optional[float] = None,
                perturbation: Optional[perturb.Perturbation] = None) -> Dict[str, np.ndarray]:
  """Deterministic rollout of B robots (keys [B, 2], batched FaultState) for `steps` control steps.

  perturbation: its DRConfig runs in the env (EnvConfig.dr); a push window sets each robot's first
  kick to perturb.first_push_time of its key (the native backend's time); native-only switches
  (rough floor, accurate solver) are refused."""
  import jax
  p = perturbation or perturb.Perturbation()
  if p.native_only:
    raise ValueError(f"MJX cannot run {' or '.join(p.native_only)}: native MuJoCo only (--backend mujoco)")
  env = get_env(eval_env_config(lp, init_noise, p.dr))
  _check_layout(env, lp)
  acts = activations(lp.policy)
  keys = np.asarray(keys)
  push_t = None if p.push_window_s is None else np.asarray(
      [perturb.first_push_time(p, k) for k in keys], np.float32)
  fn = _mjx_rollout_fn(env, int(steps), acts, push_t is not None)
  args = (actor_params(lp.policy), keys, fault) + (() if push_t is None else (push_t,))
  out = jax.device_get(fn(*args))
  return finish_trajectory(out, lp.control_dt)
