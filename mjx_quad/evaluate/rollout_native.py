"""The native-MuJoCo backend: plain `mujoco.MjData` on the CPU (float64), written from
policy.json alone (native_robot.py's `NativeRobot` reads its observation terms and sources and its
action mapping): a sim-to-sim check of the export, with the same inputs and trajectory dict as
`rollout_mjx.rollout_mjx`.

PD at every physics step with clipping; a free joint gets exactly 0 torque from onset; a
locked joint gets 0 motor torque and its `<joint>_lock` equality turned on
(`d.eq_active[i] = 1`, `m.eq_data[i, 0] = angle - m.qpos0[qposadr]`, on a per-run copy of
the MjModel).

Perturbations (`perturb.Perturbation`: a DRConfig, the rough floor, the accurate solver, a gyro
bias) act on a per-robot copy of the model and in this loop, as mjx_quad/evaluate/perturb.py says.
"""
from __future__ import annotations

import contextlib
from typing import Dict, List, Optional, Sequence

import numpy as np

from mjx_quad.evaluate import perturb
from mjx_quad.sim import observation
from mjx_quad.evaluate.metrics import finish_trajectory
from mjx_quad.evaluate.native_robot import (  # noqa: F401  (part of this backend's names)
    MEASURED, NATIVE_SOURCES, PATH_SOURCE, NativeRobot)
from mjx_quad.evaluate.rollout_mjx import LoadedPolicy

RECORDABLE = ("obs", "torque", "kick")


def fault_dicts(fault) -> List[Dict[str, np.ndarray]]:
  """A batched FaultState -> one numpy dict of its fields per robot."""
  f = {k: np.asarray(getattr(fault, k)) for k in ("free", "locked", "onset_s", "lock_angle")}
  return [{k: v[b] for k, v in f.items()} for b in range(f["free"].shape[0])]


@contextlib.contextmanager
def one_blas_thread():
  """numpy's OpenBLAS on one thread while the loop runs (restored after): the actor's small matmuls
  on B observations take ~0.3 ms so and ~20 ms with two threads on two busy cores. A no-op where
  no OpenBLAS is loaded."""
  import ctypes
  get = put = None
  try:
    with open("/proc/self/maps") as f:
      path = next((ln.split()[-1] for ln in f if "openblas" in ln.lower() and ".so" in ln), None)
    lib = ctypes.CDLL(path) if path else None
    for p, x in ((p, x) for p in ("scipy_openblas_", "openblas_") for x in ("64_", "")):
      if lib is not None and get is None and hasattr(lib, f"{p}set_num_threads{x}"):
        get, put = getattr(lib, f"{p}get_num_threads{x}"), getattr(lib, f"{p}set_num_threads{x}")
  except OSError:
    pass
  n = get() if get else None
  if put:
    put(1)
  try:
    yield
  finally:
    if put:
      put(n)


def world_model(nr: NativeRobot, p: perturb.Perturbation):
  """The MjModel every robot's copy starts from: the policy's world, or its rough-floor twin."""
  return nr.model if p.floor == "flat" else perturb.rough_model(nr.model_path, nr.world, p.floor)


def rollout_native(lp: LoadedPolicy, keys: np.ndarray, fault, steps: int,
                   init_noise: Optional[float] = None, actions: Optional[np.ndarray] = None,
                   native: Optional[NativeRobot] = None,
                   perturbation: Optional[perturb.Perturbation] = None,
                   record: Sequence[str] = ()) -> Dict[str, np.ndarray]:
  """Native-MuJoCo rollout of B robots (float64, CPU), same inputs and output as `rollout_mjx`.

  actions [B, T, 12]: scripted actions (open loop) instead of the policy.
  perturbation: the physics, actuation, timing and sensing the robots run under (nominal if None);
    each robot's draw comes from its start key (perturb.sample).
  record: extra trajectory keys: 'obs' [B, T, D] (what the policy saw at each step), 'torque'
    [B, T * substeps, 12] (motor torque at each physics step), 'kick' [B, T, 2] (push at each step).
  """
  import mujoco
  nr = native or NativeRobot(lp)
  p = perturbation or perturb.Perturbation()
  bad = set(record) - set(RECORDABLE)
  if bad:
    raise ValueError(f"record: unknown keys {sorted(bad)}; known: {', '.join(RECORDABLE)}")
  noise = lp.env_config.init_noise if init_noise is None else float(init_noise)
  keys = np.asarray(keys)
  B, nj = keys.shape[0], len(nr.joints)
  fault = fault_dicts(fault)
  base = world_model(nr, p)
  draws = [perturb.sample(p, keys[b], nj, nr.physics_dt) for b in range(B)]
  noise_rng = [perturb.robot_rng(keys[b], "noise") for b in range(B)] if p.dr.noise_level else None
  models, datas = [], []
  for b in range(B):
    m = perturb.robot_model(base, draws[b], p, nr.torso, nr.dadr)  # eq_data too: one copy per robot
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, nr.key_home)
    d.qpos[:] = nr.initial_qpos(keys[b], noise)
    d.qvel[:] = 0.0
    d.time = 0.0
    d.eq_active[:] = 0
    models.append(m)
    datas.append(d)
  out = {k: [[] for _ in range(B)] for k in ("qpos", "qvel", "com", "fell", "action", *record)}
  for b in range(B):
    _sample(nr, models[b], datas[b], out, b, False)
  bias = [perturb.gyro_sign(keys[b]) * p.gyro_bias for b in range(B)]  # signed, rad/s (0: none)
  with one_blas_thread():
    _loop(nr, lp, p, models, datas, draws, fault, noise_rng, actions, steps, out, record, bias)
  traj = {k: np.asarray(v) for k, v in out.items()}
  traj["action"] = traj["action"].reshape(B, steps, nj)
  traj["joint_pos"] = traj["qpos"][..., nr.qadr]
  traj["joint_vel"] = traj["qvel"][..., nr.dadr]
  return finish_trajectory(traj, nr.control_dt)


def _sample(nr: NativeRobot, m, d, out, b: int, fell: bool) -> None:
  """Robot b's sample: qpos, qvel, COM of this instant (mj_step leaves subtree_com a step behind)."""
  import mujoco
  mujoco.mj_kinematics(m, d)
  mujoco.mj_comPos(m, d)
  out["qpos"][b].append(d.qpos.copy()); out["qvel"][b].append(d.qvel.copy())
  out["com"][b].append(d.subtree_com[nr.torso].copy()); out["fell"][b].append(fell)


def _loop(nr, lp, p, models, datas, draws, fault, noise_rng, actions, steps, out, record, bias) -> None:
  """The control loop of `rollout_native`, appending each sample to `out` (lists per robot)."""
  import mujoco
  B, nj, S = len(datas), len(nr.joints), nr.substeps
  prev = np.zeros((B, nj), np.float32)
  H, base_n = nr.history, nr.base
  hist = np.zeros((B, H, base_n), np.float32)
  odo = np.zeros((B, 2))  # the odometer of a policy that observes it: 0 at the first step
  past: List[np.ndarray] = []  # every control step's actions [B, 12], for the latency
  zeros = np.zeros(nj)
  for k in range(steps):
    if actions is None or "obs" in record:  # (scripted actions: observed only to be recorded)
      ms = [nr.measure(datas[b], None if noise_rng is None else (p.dr, noise_rng[b]), bias[b]) for b in range(B)]
      if nr.observes_odometry and k > 0:  # dead reckoning on the estimator's (noisy) velocity, by the IMU's yaw
        odo = np.stack([observation.odometry_step(odo[b], nr.imu_quat(datas[b], bias[b]),
                                                  ms[b]["lin_vel"], nr.control_dt) for b in range(B)])
      obs = np.stack([nr.obs(datas[b], prev[b], *nr.active(fault[b], datas[b].time), hist[b], odo=odo[b],
                             m=ms[b]) for b in range(B)])
      if H:  # this step's base observation becomes the newest history entry
        hist = np.concatenate([obs[:, None, :base_n], hist[:, :-1]], axis=1)
      for b in range(B if "obs" in record else 0):
        out["obs"][b].append(obs[b])
    a = lp.policy(obs) if actions is None else np.asarray(actions[:, k], np.float32)
    a = np.clip(np.nan_to_num(a), -1.0, 1.0).astype(np.float32)
    past.append(a.astype(np.float64))
    for b in range(B):
      m, d, dr = models[b], datas[b], draws[b]
      kick = perturb.kick(p, dr, d.time, nr.fault_t_tol) if p.dr.push_speed != (0.0, 0.0) else None
      if kick is not None:
        d.qvel[0:2] += kick
      if "kick" in record:
        out["kick"][b].append(zeros[:2] if kick is None else kick)
      for i in range(S):
        src = perturb.acting_step(k, i, dr["latency"], S)
        ab = past[src][b] if src >= 0 else zeros
        free_now, locked_now = nr.active(fault[b], d.time)
        newly = locked_now & (d.eq_active[nr.eq_id] == 0)
        for j in np.flatnonzero(newly):
          ang = fault[b]["lock_angle"][j]
          ang = d.qpos[nr.qadr[j]] if np.isnan(ang) else float(ang)
          m.eq_data[nr.eq_id[j], 0] = ang - m.qpos0[nr.qadr[j]]
          d.eq_active[nr.eq_id[j]] = 1
        tau = nr.torque(d, ab, dr)
        tau[free_now | locked_now] = 0.0
        d.ctrl[:] = 0.0
        d.ctrl[nr.act_id] = tau
        if "torque" in record:
          out["torque"][b].append(tau)
        mujoco.mj_step(m, d)
      _sample(nr, m, d, out, b, nr.fell(d))
      out["action"][b].append(a[b])
    prev = a
