"""Evaluation of an exported policy: rollouts (MJX batched, or native MuJoCo), metrics, scenarios.

Two backends roll the SAME scenario out and return the same trajectory dict:

* `rollout_mjx`: `QuadrupedEnv` (EnvConfig from policy.json's `env_config`) vmapped over
  robots, the actor re-created from actor.npz as jnp ops (`jax_actor`, equal to the numpy
  `Policy` to float32 rounding), the whole episode one jitted `lax.scan`. One robot per
  (start key, FaultState) pair, so any mix of faults runs in one compiled call.
* `rollout_native`: plain `mujoco.MjData` on the CPU, written from policy.json alone (its
  observation terms and sources, its action mapping): a sim-to-sim check of the export.
  PD at every physics step with clipping; a free joint gets exactly 0 torque from onset; a
  locked joint gets 0 motor torque and its `<joint>_lock` equality turned on
  (`d.eq_active[i] = 1`, `m.eq_data[i, 0] = angle - m.qpos0[qposadr]`, on a per-run copy of
  the MjModel).

Episodes never auto-reset: all `steps` control steps run; a robot that falls keeps being
simulated but every metric stops at its fall (the `valid` mask).

Trajectory dict (numpy; B robots, T control steps, samples at t = 0, dt, ..., T*dt):
  qpos [B, T+1, nq], qvel [B, T+1, nv]
  com  [B, T+1, 3]   whole-robot centre of mass = `subtree_com[torso]`, recomputed from the
                     sampled qpos (mj_kinematics + mj_comPos; `mjx.kinematics` + `mjx.com_pos`),
                     so it belongs to the same instant as qpos (mj_step leaves subtree_com one
                     physics step behind)
  rpy  [B, T+1, 3]   torso roll, pitch, yaw (ZYX, rad)
  joint_pos, joint_vel [B, T+1, 12]   in robot.JOINT_NAMES order
  action [B, T, 12]  action applied during step k -> k+1
  fell [B, T+1]      fallen (or non-finite) at sample i; valid [B, T+1] alive up to and
                     including the first fall sample
  t [T+1]

The metric helpers (`trajectory_metrics`, `com_deviation`, `valid_mask`) are pure numpy.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import sys
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from mjx_quad import export, robot
from mjx_quad.config import EnvConfig, env_config_from_dict
from mjx_quad.export import PolicyError

# The seed paper's scenarios (each a named fault spec).
SCENARIOS = {
    "seed-sim": "FR_knee:free",        # right-front knee swings free from the start
    "seed-onset": "FR_knee:free@0.2",  # walks healthy, the FR knee fails at 0.2 s
    "healthy": "none",
}
# The seed's COM deviation claims (faulty vs healthy COM path), for reference in reports.
SEED_TARGETS_MM = {"max_dx_mm": 8.0, "max_dy_mm": 5.0}
MIN_SPEED_MPS = 0.01  # a healthy robot slower than this stands: no speed ratio against it
COM_SOURCE = ("subtree_com[torso] (whole-robot centre of mass), recomputed from each sampled "
              "qpos with kinematics + comPos")
METRIC_KEYS = ("max_dx_mm", "max_dy_mm", "lateral_drift_mm", "distance_m", "mean_speed_mps",
               "fell", "time_to_fall_s")


class EvalError(ValueError):
  """Bad evaluation input (unknown scenario, bad option value)."""


# ============================================================================ metrics (numpy)
def valid_mask(fell: np.ndarray) -> np.ndarray:
  """[..., T+1] fall flags -> alive mask: True up to and including the first fallen sample."""
  fell = np.asarray(fell, bool)
  before = np.cumsum(fell, axis=-1) - fell  # falls strictly before each sample
  return before == 0


def first_fall(fell: np.ndarray) -> Optional[int]:
  """Index of the first fallen sample of one trajectory [T+1], or None."""
  idx = np.flatnonzero(np.asarray(fell, bool))
  return int(idx[0]) if idx.size else None


def trajectory_metrics(com: np.ndarray, dt: float, fell: Optional[np.ndarray] = None) -> Dict[str, Any]:
  """Metrics of ONE COM path com [T+1, >=2] sampled every dt (sample 0 at t = 0).

  fell [T+1]: fallen at sample i (None = never). Everything after the first fall is ignored.
    distance_m        x(t_end) - x(0), t_end = the first fall sample or the last one
    mean_speed_mps    distance_m / t_end (0 if t_end = 0)
    lateral_drift_mm  max |y(t) - y(0)| over [0, t_end], mm
    fell, time_to_fall_s (None if no fall), duration_s (= t_end)
  """
  com = np.asarray(com, np.float64)
  n = com.shape[0]
  k = None if fell is None else first_fall(fell)
  end = n - 1 if k is None else k
  finite = np.all(np.isfinite(com[: end + 1, :2]), axis=-1)
  if not finite.all():  # non-finite physics (counted as a fall): stop at the last finite sample
    end = max(int(np.argmin(finite)) - 1, 0)
  x, y = com[: end + 1, 0], com[: end + 1, 1]
  t_end = end * dt
  dist = float(x[-1] - x[0])
  return {
      "distance_m": dist,
      "mean_speed_mps": dist / t_end if t_end > 0 else 0.0,
      "lateral_drift_mm": float(np.max(np.abs(y - y[0]))) * 1e3,
      "fell": k is not None,
      "time_to_fall_s": None if k is None else k * dt,
      "duration_s": t_end,
  }


def com_deviation(com_f: np.ndarray, com_h: np.ndarray, valid: Optional[np.ndarray] = None
                  ) -> Dict[str, float]:
  """Faulty vs healthy COM path (DESIGN "COM deviation"): max_t |x_f - x_h|, |y_f - y_h| in mm.

  com_f, com_h [T+1, >=2] on the same time grid; valid [T+1] restricts the max to samples
  where both robots are still up (e.g. valid_mask(fell_f) & valid_mask(fell_h)).
  """
  com_f = np.asarray(com_f, np.float64)
  com_h = np.asarray(com_h, np.float64)
  if com_f.shape != com_h.shape:
    raise ValueError(f"COM paths must have the same shape, got {com_f.shape} and {com_h.shape}")
  d = np.abs(com_f[:, :2] - com_h[:, :2])
  keep = np.all(np.isfinite(d), axis=-1)
  if valid is not None:
    keep &= np.asarray(valid, bool)
  d = d[keep]
  if d.shape[0] == 0:
    return {"max_dx_mm": 0.0, "max_dy_mm": 0.0}
  return {"max_dx_mm": float(d[:, 0].max()) * 1e3, "max_dy_mm": float(d[:, 1].max()) * 1e3}


def episode_metrics(traj: Dict[str, np.ndarray], i: int, ref: Optional[int], dt: float
                    ) -> Dict[str, Any]:
  """The METRIC_KEYS of robot i of a trajectory batch, COM deviation against robot `ref`."""
  m = trajectory_metrics(traj["com"][i], dt, traj["fell"][i])
  if ref is None or ref == i:
    m.update(max_dx_mm=0.0, max_dy_mm=0.0)
  else:
    both = traj["valid"][i] & traj["valid"][ref]
    m.update(com_deviation(traj["com"][i], traj["com"][ref], both))
  return m


def summarize(eps: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
  """Mean/max of per-episode metrics over episodes."""
  fell = np.array([e["fell"] for e in eps], bool)
  out = {"episodes": len(eps), "success_rate": float(1.0 - fell.mean()) if len(eps) else None}
  for k in ("distance_m", "mean_speed_mps", "lateral_drift_mm", "max_dx_mm", "max_dy_mm"):
    v = np.array([e[k] for e in eps], np.float64)
    out[f"mean_{k}" if not k.startswith("mean_") else k] = float(v.mean())
    out[f"max_{k}" if not k.startswith("max_") else k] = float(v.max())
  ttf = [e["time_to_fall_s"] for e in eps if e["time_to_fall_s"] is not None]
  out["mean_time_to_fall_s"] = float(np.mean(ttf)) if ttf else None
  return out


def quat_to_rpy_np(q: np.ndarray) -> np.ndarray:
  """(w, x, y, z) [..., 4] -> (roll, pitch, yaw) [..., 3], the env's ZYX formula, in numpy."""
  q = np.asarray(q, np.float64)
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
  pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
  yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
  return np.stack([roll, pitch, yaw], -1)


# ============================================================================ policy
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
  from mjx_quad import world
  rec = lp.meta.get("robot")
  if rec is None:  # exported before robot specs: our own robot
    if robot_path is None:
      return lp
    rec = dict(world.identity(dataclasses.replace(lp.env_config, robot=None)),
               mjcf_sha256=(lp.meta.get("model") or {}).get("sha256"))
  cfg = lp.env_config if robot_path is None else dataclasses.replace(
      lp.env_config, robot=robot_path, model_path=None)
  try:
    now = world.identity(cfg)
  except (ValueError, OSError) as e:
    raise PolicyError(f"policy {lp.path!r}: its robot cannot be loaded: {str(e).splitlines()[0]}") from None
  same, what = world.same_robot(rec, now)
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


# ============================================================================ scenario -> faults
def resolve_fault(spec: str, n: int, seed: int, cfg: EnvConfig):
  """A spec -> a batched FaultState of n robots (a distribution spec is sampled per robot)."""
  import jax
  from mjx_quad import faults
  fs = faults.parse_spec(spec)
  if fs.deterministic:
    one = faults.parse(spec)
    return jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], n, 0), one)
  keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), 7919), n)
  return jax.device_get(jax.jit(jax.vmap(lambda k: faults.sample(fs, cfg.fault_sampler, k)))(keys))


def stack_faults(items: Sequence[Any]):
  """A list of FaultState (unbatched) -> one batched FaultState (numpy)."""
  import jax
  return jax.tree.map(lambda *x: np.stack([np.asarray(v) for v in x]), *items)


def concat_faults(a, b):
  import jax
  return jax.tree.map(lambda x, y: np.concatenate([np.asarray(x), np.asarray(y)]), a, b)


def start_keys(seed: int, n: int) -> np.ndarray:
  import jax
  return np.asarray(jax.random.split(jax.random.PRNGKey(seed), n))


def eval_env_config(lp: LoadedPolicy, init_noise: Optional[float] = None) -> EnvConfig:
  """The policy's EnvConfig with the fault handled per robot ('none' here; FaultStates are passed
  explicitly to reset, so one compiled rollout serves every fault)."""
  kw = {"fault": "none"}
  if init_noise is not None:
    kw["init_noise"] = float(init_noise)
  return dataclasses.replace(lp.env_config, **kw)


# ============================================================================ MJX backend
_ENVS: Dict[Any, Any] = {}
_ROLLOUTS: Dict[Any, Any] = {}


def get_env(cfg: EnvConfig):
  """One QuadrupedEnv per EnvConfig per process (its compiled rollouts are cached with it)."""
  from mjx_quad.env import QuadrupedEnv
  if cfg not in _ENVS:
    _ENVS[cfg] = QuadrupedEnv(cfg)
  return _ENVS[cfg]


def _check_layout(env, lp: LoadedPolicy) -> None:
  got = [(n, int(s), float(sc), src) for n, s, sc, src in env.obs_layout()]
  want = [(t["name"], int(t["size"]), float(t["scale"]), t.get("source"))
          for t in lp.meta["observation"]["terms"]]
  if got != want:
    raise PolicyError(f"policy {lp.path!r}: observation terms {want} do not match the environment's {got}")


def _mjx_rollout_fn(env, steps: int, acts: Tuple[str, ...]):
  """jit((params, keys [B], FaultState [B]) -> trajectory dict [B, T+1, ...]), cached."""
  key = (env.config, steps, acts)
  if key in _ROLLOUTS:
    return _ROLLOUTS[key]
  import jax
  import jax.numpy as jnp
  from mujoco import mjx
  actor = jax_actor(acts)
  torso = env.robot.torso_id
  qadr = jnp.asarray(env.robot.qpos_adr)
  dadr = jnp.asarray(env.robot.dof_adr)

  def com_of(d):
    d = mjx.com_pos(env.mjx_model, mjx.kinematics(env.mjx_model, d))
    return d.subtree_com[torso]

  def sample(state, fell):
    d = state.pipeline_state
    return {"qpos": d.qpos, "qvel": d.qvel, "com": jax.vmap(com_of)(d), "fell": fell}

  def run(params, keys, fault):
    state = jax.vmap(env.reset)(keys, fault)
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


def _finish(traj: Dict[str, np.ndarray], dt: float) -> Dict[str, np.ndarray]:
  traj = {k: np.asarray(v) for k, v in traj.items()}
  traj["fell"] = traj["fell"].astype(bool)
  traj["valid"] = valid_mask(traj["fell"])
  traj["rpy"] = quat_to_rpy_np(traj["qpos"][..., 3:7])
  traj["t"] = np.arange(traj["qpos"].shape[1]) * dt
  return traj


def rollout_mjx(lp: LoadedPolicy, keys: np.ndarray, fault, steps: int,
                init_noise: Optional[float] = None) -> Dict[str, np.ndarray]:
  """Deterministic rollout of B robots (keys [B, 2], batched FaultState) for `steps` control steps."""
  import jax
  env = get_env(eval_env_config(lp, init_noise))
  _check_layout(env, lp)
  acts = activations(lp.policy)
  fn = _mjx_rollout_fn(env, int(steps), acts)
  out = jax.device_get(fn(actor_params(lp.policy), np.asarray(keys), fault))
  return _finish(out, lp.control_dt)


# ============================================================================ native MuJoCo backend
# The observation terms this backend knows, by name, with the `source` policy.json must state.
NATIVE_SOURCES = {
    "height": "qpos[2]",
    "lateral": "qpos[1]",
    "quat": "qpos[3:7]",
    "lin_vel": "qvel[0:3]",
    "ang_vel": "qvel[3:6]",
    "joint_pos": "qpos[jnt_qposadr[joints]] - home_joints",
    "joint_vel": "qvel[jnt_dofadr[joints]]",
    "prev_action": "previous action",
    "fault_free": "free & (time >= onset)",
    "fault_locked": "locked & (time >= onset)",
}


class NativeRobot:
  """Everything the native backend needs, resolved from policy.json and the MJCF by name."""

  def __init__(self, lp: LoadedPolicy, model_path: Optional[str] = None):
    import mujoco
    meta = lp.meta
    self.lp = lp
    act = meta["action"]
    self.joints = list(act["joints"])
    if lp.env_config.robot is not None and model_path is None:
      # the same world QuadrupedEnv builds from the policy's robot spec (mjx_quad.world)
      from mjx_quad import world
      self.model, info, _ = world.load(lp.env_config)
      self.qadr, self.dadr = np.asarray(info.qpos_adr), np.asarray(info.dof_adr)
      self.act_id, self.eq_id = np.asarray(info.actuator_id), np.asarray(info.lock_eq_id)
      self.torso, self.key_home = int(info.torso_id), int(info.home_key_id)
      path = info.model_path
    else:
      path = model_path or lp.env_config.model_path or robot.DEFAULT_MODEL
      self.model = robot.load_model(path)
      want = (meta.get("model") or {}).get("sha256")
      if want and want != robot.file_sha256(path):
        print(f"warning: model {path!r} differs from the one the policy was exported with "
              f"(sha256 {want[:12]}...)", file=sys.stderr)
      m = self.model
      jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.joints]
      if min(jid) < 0:
        raise PolicyError(f"policy joints {self.joints} not all in model {path!r}")
      self.qadr = np.asarray(m.jnt_qposadr[jid])
      self.dadr = np.asarray(m.jnt_dofadr[jid])
      self.act_id = np.asarray([[a for a in range(m.nu) if m.actuator_trnid[a, 0] == j][0] for j in jid])
      self.eq_id = np.asarray([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"{n}_lock")
                               for n in self.joints])
      self.torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.TORSO_BODY)
      self.key_home = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, robot.HOME_KEY)
    m = self.model
    self.mode = act["mode"]
    if self.mode not in ("pd", "torque"):
      raise PolicyError(f"policy {lp.path!r}: unknown action mode {self.mode!r}")
    self.home = np.asarray(act["home_joints"], np.float64)
    self.target_range = float(act["target_range_rad"])
    self.kp, self.kd, self.limit = float(act["kp"]), float(act["kd"]), float(act["torque_limit"])
    self.control_dt = float(meta["control_dt"])
    self.physics_dt = float(meta["physics_dt"])
    if abs(self.physics_dt - m.opt.timestep) > 1e-12:
      raise PolicyError(f"policy {lp.path!r} has physics_dt {self.physics_dt} but the model's "
                        f"timestep is {m.opt.timestep}")
    self.substeps = int(round(self.control_dt / self.physics_dt))
    self.fault_t_tol = 0.1 * self.physics_dt  # as QuadrupedEnv: onsets on the substep grid fire on time
    self.terms = []
    for t in meta["observation"]["terms"]:
      name, src = t["name"], t.get("source")
      if NATIVE_SOURCES.get(name) != src:
        raise PolicyError(f"policy {lp.path!r}: observation term {name!r} with source {src!r} is not "
                          f"supported by the native backend")
      self.terms.append((name, int(t["offset"]), int(t["size"]), float(t["scale"])))
    cfg = lp.env_config
    self.min_height = cfg.min_height
    self.max_tilt = math.radians(cfg.max_tilt_deg)

  def initial_qpos(self, key, init_noise: float) -> np.ndarray:
    """The start pose QuadrupedEnv.reset draws from `key`: home keyframe + uniform joint noise."""
    import jax
    _, k_q, _ = jax.random.split(key, 3)
    noise = init_noise * jax.random.uniform(k_q, (len(self.joints),), minval=-1.0, maxval=1.0)
    q = np.array(self.model.key_qpos[self.key_home], np.float64)
    q[self.qadr] = (q[self.qadr].astype(np.float32) + np.asarray(noise, np.float32))
    return q

  def active(self, fault_b: Dict[str, np.ndarray], t: float) -> Tuple[np.ndarray, np.ndarray]:
    """(free_now, locked_now) of one robot's fault (numpy dict of FaultState fields) at time t."""
    on = t + self.fault_t_tol >= fault_b["onset_s"]
    return fault_b["free"] & on, fault_b["locked"] & on

  def obs(self, d, prev_action: np.ndarray, free_now: np.ndarray, locked_now: np.ndarray) -> np.ndarray:
    parts = {
        "height": lambda: d.qpos[2:3],
        "lateral": lambda: d.qpos[1:2],
        "quat": lambda: d.qpos[3:7],
        "lin_vel": lambda: d.qvel[0:3],
        "ang_vel": lambda: d.qvel[3:6],
        "joint_pos": lambda: d.qpos[self.qadr] - self.home,
        "joint_vel": lambda: d.qvel[self.dadr],
        "prev_action": lambda: prev_action,
        "fault_free": lambda: free_now.astype(np.float64),
        "fault_locked": lambda: locked_now.astype(np.float64),
    }
    out = np.zeros(self.lp.policy.obs_size, np.float64)
    for name, off, size, scale in self.terms:
      out[off:off + size] = np.asarray(parts[name](), np.float64) * scale
    return out.astype(np.float32)

  def torque(self, d, a: np.ndarray) -> np.ndarray:
    if self.mode == "pd":
      q, dq = d.qpos[self.qadr], d.qvel[self.dadr]
      tau = self.kp * (self.home + a * self.target_range - q) - self.kd * dq
    else:
      tau = a * self.limit
    return np.clip(tau, -self.limit, self.limit)

  def fell(self, d) -> bool:
    if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
      return True
    r, p, _ = quat_to_rpy_np(d.qpos[3:7])
    return bool(d.qpos[2] < self.min_height or abs(r) > self.max_tilt or abs(p) > self.max_tilt)


def fault_dicts(fault) -> List[Dict[str, np.ndarray]]:
  """A batched FaultState -> one numpy dict of its fields per robot."""
  f = {k: np.asarray(getattr(fault, k)) for k in ("free", "locked", "onset_s", "lock_angle")}
  return [{k: v[b] for k, v in f.items()} for b in range(f["free"].shape[0])]


def rollout_native(lp: LoadedPolicy, keys: np.ndarray, fault, steps: int,
                   init_noise: Optional[float] = None, actions: Optional[np.ndarray] = None,
                   native: Optional[NativeRobot] = None) -> Dict[str, np.ndarray]:
  """Native-MuJoCo rollout of B robots (float64, CPU), same inputs and output as `rollout_mjx`.

  actions [B, T, 12]: scripted actions (open loop) instead of the policy.
  """
  import mujoco
  nr = native or NativeRobot(lp)
  noise = lp.env_config.init_noise if init_noise is None else float(init_noise)
  keys = np.asarray(keys)
  B = keys.shape[0]
  fault = fault_dicts(fault)
  models, datas = [], []
  for b in range(B):
    m = copy.deepcopy(nr.model)  # eq_data is a model field: one copy per robot
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, nr.key_home)
    d.qpos[:] = nr.initial_qpos(keys[b], noise)
    d.qvel[:] = 0.0
    d.time = 0.0
    d.eq_active[:] = 0
    models.append(m)
    datas.append(d)
  nj = len(nr.joints)
  prev = np.zeros((B, nj), np.float32)

  def rec(b):
    m, d = models[b], datas[b]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    return d.qpos.copy(), d.qvel.copy(), d.subtree_com[nr.torso].copy()

  out = {k: [] for k in ("qpos", "qvel", "com", "fell", "action")}
  for b in range(B):
    q, v, c = rec(b)
    out["qpos"].append([q]); out["qvel"].append([v]); out["com"].append([c])
    out["fell"].append([False]); out["action"].append([])
  for k in range(steps):
    if actions is None:
      obs = np.stack([nr.obs(datas[b], prev[b], *nr.active(fault[b], datas[b].time)) for b in range(B)])
      a = lp.policy(obs)
    else:
      a = np.asarray(actions[:, k], np.float32)
    a = np.clip(np.nan_to_num(a), -1.0, 1.0).astype(np.float32)
    for b in range(B):
      m, d = models[b], datas[b]
      ab = a[b].astype(np.float64)
      for _ in range(nr.substeps):
        free_now, locked_now = nr.active(fault[b], d.time)
        newly = locked_now & (d.eq_active[nr.eq_id] == 0)
        for j in np.flatnonzero(newly):
          ang = fault[b]["lock_angle"][j]
          ang = d.qpos[nr.qadr[j]] if np.isnan(ang) else float(ang)
          m.eq_data[nr.eq_id[j], 0] = ang - m.qpos0[nr.qadr[j]]
          d.eq_active[nr.eq_id[j]] = 1
        tau = nr.torque(d, ab)
        tau[free_now | locked_now] = 0.0
        d.ctrl[:] = 0.0
        d.ctrl[nr.act_id] = tau
        mujoco.mj_step(m, d)
      q, v, c = rec(b)
      out["qpos"][b].append(q); out["qvel"][b].append(v); out["com"][b].append(c)
      out["fell"][b].append(nr.fell(d)); out["action"][b].append(a[b])
    prev = a
  traj = {k: np.asarray(v) for k, v in out.items()}
  traj["action"] = traj["action"].reshape(B, steps, nj)
  traj["joint_pos"] = traj["qpos"][..., nr.qadr]
  traj["joint_vel"] = traj["qvel"][..., nr.dadr]
  return _finish(traj, nr.control_dt)


def rollout(lp: LoadedPolicy, keys, fault, steps: int, backend: str = "mjx",
            init_noise: Optional[float] = None) -> Dict[str, np.ndarray]:
  if backend == "mjx":
    return rollout_mjx(lp, keys, fault, steps, init_noise)
  if backend == "mujoco":
    return rollout_native(lp, keys, fault, steps, init_noise)
  raise EvalError(f"unknown backend {backend!r}; expected 'mjx' or 'mujoco'")


# ============================================================================ experiments
def steps_for(lp: LoadedPolicy, duration_s: Optional[float]) -> int:
  dur = lp.env_config.episode_s if duration_s is None else float(duration_s)
  steps = int(round(dur / lp.control_dt))
  if steps < 1 or not math.isfinite(dur):
    raise EvalError(f"duration must be at least one control step ({lp.control_dt} s), got {duration_s!r}")
  return steps


def first_onset(fault_b) -> Tuple[List[int], Optional[float]]:
  """(failed joint indices, earliest onset in s) of one robot's (numpy) FaultState."""
  failed = np.flatnonzero(np.asarray(fault_b.free) | np.asarray(fault_b.locked)).tolist()
  on = np.asarray(fault_b.onset_s)[failed]
  return failed, (round(float(on.min()), 6) if len(failed) else None)  # float32 0.2 -> 0.2


def run_scenario(lp: LoadedPolicy, spec: str, *, episodes: int = 1, seed: int = 0,
                 backend: str = "mjx", duration_s: Optional[float] = None,
                 init_noise: float = 0.0) -> Dict[str, Any]:
  """Faulty (spec) vs healthy robot from the same starts: E faulty + E healthy robots, one batch.

  Returns {"metrics": metrics.json dict, "traj": trajectory batch (faulty 0..E-1, healthy E..2E-1),
           "fault": batched FaultState}.
  """
  from mjx_quad import faults
  if episodes < 1:
    raise EvalError(f"--episodes must be >= 1, got {episodes!r}")
  faults.parse_spec(spec)
  steps = steps_for(lp, duration_s)
  keys = start_keys(seed, episodes)
  f_faulty = resolve_fault(spec, episodes, seed, lp.env_config)
  f_healthy = resolve_fault("none", episodes, seed, lp.env_config)
  fault = concat_faults(f_faulty, f_healthy)
  traj = rollout(lp, np.concatenate([keys, keys]), fault, steps, backend, init_noise)
  dt = lp.control_dt
  E = episodes
  faulty = [episode_metrics(traj, e, E + e, dt) for e in range(E)]
  healthy = [episode_metrics(traj, E + e, None, dt) for e in range(E)]
  ep0 = type(f_faulty)(**{k: np.asarray(getattr(f_faulty, k))[0] for k in ("free", "locked", "onset_s", "lock_angle")})
  failed, onset = first_onset(ep0)
  metrics = {
      "fault": spec, "fault_episode0": faults.describe(ep0), "backend": backend,
      "policy": os.path.abspath(lp.path), "policy_fault": lp.meta.get("fault"),
      "episodes": E, "seed": seed, "init_noise": init_noise, "steps": steps,
      "control_dt": dt, "duration_s": steps * dt,
      "failed_joints": [robot.JOINT_NAMES[j] for j in failed], "onset_s": onset,
      "com_source": COM_SOURCE,
      "deviation_definition": "faulty vs healthy robot, same start (key), command and duration; "
                              "max over t while both are up",
      "faulty": {k: faulty[0][k] for k in METRIC_KEYS},
      "healthy": {k: healthy[0][k] for k in METRIC_KEYS},
      "summary": {"faulty": summarize(faulty), "healthy": summarize(healthy)},
      "per_episode": {"faulty": faulty, "healthy": healthy},
      "seed_targets_mm": SEED_TARGETS_MM,
  }
  return {"metrics": metrics, "traj": traj, "fault": fault, "failed": failed, "onset": onset}


def matrix_specs(onset_s: float = 0.0) -> List[str]:
  """'none' + every single-joint fault (12 joints x free/locked), onset at onset_s."""
  from mjx_quad import faults
  suffix = f"@{onset_s:g}" if onset_s > 0 else ""
  return ["none"] + [f"{j}:{k}{suffix}" for j in robot.JOINT_NAMES for k in faults.KINDS]


def run_matrix(lp: LoadedPolicy, *, episodes: int = 32, seed: int = 0, backend: str = "mjx",
               duration_s: Optional[float] = None, init_noise: Optional[float] = None,
               onset_s: float = 0.0) -> Dict[str, Any]:
  """Every single-joint fault and healthy, each over the same `episodes` random starts, in ONE batch."""
  from mjx_quad import faults
  if episodes < 1:
    raise EvalError(f"--episodes must be >= 1, got {episodes!r}")
  specs = matrix_specs(onset_s)
  S, E = len(specs), episodes
  steps = steps_for(lp, duration_s)
  keys = start_keys(seed, E)
  fault = stack_faults([faults.parse(s) for s in specs for _ in range(E)])
  traj = rollout(lp, np.tile(keys, (S, 1)), fault, steps, backend, init_noise)
  dt = lp.control_dt
  rows = {}
  for s, spec in enumerate(specs):
    eps = [episode_metrics(traj, s * E + e, None if s == 0 else e, dt) for e in range(E)]
    rows[spec] = summarize(eps)
  v_h = rows["none"]["mean_speed_mps"]
  for spec, r in rows.items():
    r["speed_rel_healthy"] = (r["mean_speed_mps"] / v_h) if abs(v_h) >= MIN_SPEED_MPS else None
  table = {j: {k: rows[[s for s in specs if s.startswith(f"{j}:{k}")][0]] for k in faults.KINDS}
           for j in robot.JOINT_NAMES}
  noise = lp.env_config.init_noise if init_noise is None else init_noise
  return {
      "metrics": {
          "policy": os.path.abspath(lp.path), "policy_fault": lp.meta.get("fault"), "backend": backend,
          "episodes": E, "seed": seed, "init_noise": noise, "onset_s": onset_s, "steps": steps,
          "control_dt": dt, "duration_s": steps * dt, "com_source": COM_SOURCE,
          "definitions": {
              "success_rate": "share of episodes without a fall over the whole duration",
              "speed_rel_healthy": "mean speed (distance / time up) over episodes, divided by the "
                                   "healthy robot's (null if the healthy robot does not walk, |v| < 1 cm/s)",
              "mean_lateral_drift_mm": "mean over episodes of max_t |y(t) - y(0)|",
              "mean_max_dy_mm": "mean over episodes of max_t |y_f(t) - y_h(t)|, healthy robot of the same start",
          },
          "healthy": rows["none"],
          "matrix": table,
          "scenarios": specs,
      },
      "traj": traj,
  }


# ============================================================================ reports
def _fmt(v, spec=".1f"):
  if v is None:
    return "-"
  if isinstance(v, bool):
    return "yes" if v else "no"
  return format(v, spec)


def scenario_table(metrics: Dict[str, Any]) -> str:
  head = (f"{'run':8s} {'fell':>4s} {'t_fall s':>8s} {'dist m':>7s} {'v m/s':>7s} {'drift mm':>8s} "
          f"{'max|dx| mm':>10s} {'max|dy| mm':>10s}")
  f0 = metrics.get("fault_episode0", metrics["fault"])
  drawn = "" if f0 == metrics["fault"] else f", drawn {f0}"
  lines = [f"fault {metrics['fault']} ({metrics['backend']}, {metrics['duration_s']:g} s, "
           f"episode 0 of {metrics['episodes']}{drawn})", head, "-" * len(head)]
  for name in ("faulty", "healthy"):
    r = metrics[name]
    lines.append(f"{name:8s} {_fmt(r['fell']):>4s} {_fmt(r['time_to_fall_s'], '.2f'):>8s} "
                 f"{r['distance_m']:7.3f} {r['mean_speed_mps']:7.3f} {r['lateral_drift_mm']:8.1f} "
                 f"{r['max_dx_mm']:10.1f} {r['max_dy_mm']:10.1f}")
  if metrics["episodes"] > 1:
    s = metrics["summary"]
    lines.append(f"over {metrics['episodes']} episodes: success faulty {s['faulty']['success_rate']:.0%}, "
                 f"healthy {s['healthy']['success_rate']:.0%}; mean max|dx| {s['faulty']['mean_max_dx_mm']:.1f} mm, "
                 f"mean max|dy| {s['faulty']['mean_max_dy_mm']:.1f} mm")
  return "\n".join(lines)


def matrix_table(metrics: Dict[str, Any]) -> str:
  h = metrics["healthy"]
  cols = f"{'succ':>5s} {'v/v_h':>6s} {'drift':>7s} {'max|dy|':>7s}"
  w = len(cols)
  lines = [f"fault-tolerance matrix ({metrics['episodes']} starts each, {metrics['duration_s']:g} s, "
           f"{metrics['backend']}); healthy: success {h['success_rate']:.0%}, "
           f"v {h['mean_speed_mps']:.3f} m/s, drift {h['mean_lateral_drift_mm']:.1f} mm "
           f"(drift, max|dy|: episode means, mm)",
           f"{'':8s} | {'free':^{w}s} | {'locked':^{w}s}",
           f"{'joint':8s} | {cols} | {cols}"]
  lines.append("-" * len(lines[-1]))
  for j, row in metrics["matrix"].items():
    cells = []
    for k in ("free", "locked"):
      r = row[k]
      cells.append(f"{r['success_rate']:5.0%} {_fmt(r['speed_rel_healthy'], '.2f'):>6s} "
                   f"{r['mean_lateral_drift_mm']:7.1f} {r['mean_max_dy_mm']:7.1f}")
    lines.append(f"{j:8s} | {cells[0]} | {cells[1]}")
  return "\n".join(lines)


def write_json(path: str, obj) -> None:
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump(obj, f, indent=1, allow_nan=False, default=_json_default)
  os.replace(tmp, path)


def _json_default(x):
  if isinstance(x, (np.floating, np.integer, np.bool_)):
    return x.item()
  if isinstance(x, np.ndarray):
    return x.tolist()
  raise TypeError(f"not JSON serialisable: {type(x)}")
