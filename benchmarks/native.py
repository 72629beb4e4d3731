"""CPU row: native MuJoCo (C, multithreaded `mujoco.rollout`) on the same model.

What a user without a GPU has. `mujoco.rollout.Rollout(nthread=T).rollout(model, [MjData] * T,
initial_state, control, nstep=...)` steps `nbatch` independent robots open-loop; controls are
fixed at zero (the robot starts from the 'home' keyframe and collapses onto its feet and joint
limits, as in the MJX ceiling row). Throughput is reported in env control steps per second
(physics steps / substeps), so it compares with the MJX rows directly.
"""
from __future__ import annotations

import os
import statistics
import time
from typing import Any, Dict, Optional

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from mjx_quad.sim import world
from mjx_quad.config import EnvConfig


def native_rollout(nbatch: int, nthread: Optional[int] = None, control_steps: int = 40,
                   repeats: int = 5, min_repeat_s: float = 0.5,
                   env_config: EnvConfig = EnvConfig()) -> Dict[str, Any]:
  """nbatch robots x control_steps control steps (x substeps physics steps), zero controls."""
  nthread = nthread or os.cpu_count() or 1
  m, info, _ = world.load(env_config)  # our MJCF, or the world built from env_config.robot
  substeps = int(round(env_config.control_dt / m.opt.timestep))
  nstep = control_steps * substeps
  d = mujoco.MjData(m)
  mujoco.mj_resetDataKeyframe(m, d, info.home_key_id)
  mujoco.mj_forward(m, d)
  spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
  s0 = np.empty(mujoco.mj_stateSize(m, spec))
  mujoco.mj_getState(m, d, s0, spec)
  initial = np.tile(s0, (nbatch, 1))
  control = np.zeros((1, 1, m.nu))
  out_state = np.empty((nbatch, nstep, s0.size))
  datas = [mujoco.MjData(m) for _ in range(nthread)]
  with mj_rollout.Rollout(nthread=nthread) as r:
    def once():
      r.rollout(m, datas, initial, control, nstep=nstep, state=out_state)
    t0 = time.perf_counter()
    once()
    first = time.perf_counter() - t0
    calls = max(1, round(min_repeat_s / max(first, 1e-9)))
    per_call = []
    for _ in range(repeats):
      t0 = time.perf_counter()
      for _ in range(calls):
        once()
      per_call.append((time.perf_counter() - t0) / calls)
  call_s = statistics.median(per_call)
  spread = (max(per_call) - min(per_call)) / call_s
  return {"row": "cpu_native", "num_envs": nbatch, "threads": nthread, "substeps": substeps,
          "control_steps_per_call": control_steps, "env_steps_per_s": nbatch * control_steps / call_s,
          "physics_steps_per_s": nbatch * nstep / call_s, "call_s": call_s, "calls_per_repeat": calls,
          "repeats": repeats, "repeat_call_s": per_call, "spread": spread, "first_call_s": first,
          "compile_s": 0.0, "finite": bool(np.all(np.isfinite(out_state[:, -1])))}
