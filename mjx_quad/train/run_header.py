"""The run's header: what a training run prints before its first iteration (robot, observation,
robots and device, fault, reward; the replay buffer and iteration; the stop rule; the devices)."""
from __future__ import annotations

import os
from typing import List

import jax

from mjx_quad.train import distributed


def robot_header(env_config) -> str:
  """The run header's robot: the spec's name and file (our robot's built-in model when unset)."""
  from mjx_quad.sim import robot, robot_spec

  def short(path):  # packaged files as models/..., others relative to the working directory
    if path.startswith(robot.MODEL_DIR + os.sep):
      return "models/" + os.path.relpath(path, robot.MODEL_DIR)
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel
  if not env_config.robot:
    return f"robot 'quadruped' ({short(robot.DEFAULT_MODEL)}, built in)"
  spec = robot_spec.load(env_config.robot, check_model=False)
  return f"robot '{spec.name}' (spec {short(spec.path)}, MJCF {os.path.basename(spec.mjcf)})"


def lines(env_config, tc, trainer, mesh, max_time_s, budget, target, out_dir) -> List[str]:
  """The header's lines, first the one that names the robot and the observation kind."""
  out: List[str] = []
  P = max(trainer.population, 1)
  steps_per_iter = tc.num_envs * tc.env_steps_per_iter
  stop_txt = {"gait": f"every learner's gait eval success >= {tc.gait_success:.0%} on each case in "
                      f"{tc.gait_consecutive} evals in a row",
              "return": f"mean return(100) >= {target:g}", "none": "budget or time only"}[tc.stop_on]
  actor = trainer.base_env.actor_observation_size
  critic = trainer.obs_size - actor  # an asymmetric critic's privileged term
  out.append(f"mjx_quad: {robot_header(env_config)}, obs '{env_config.obs}' ({actor} numbers"
             + (f"; the critic sees {critic} more" if critic else "") + f"); {tc.num_envs} robots on "
             f"{jax.devices()[0].device_kind} ({jax.default_backend()}), fault '{env_config.fault}', "
             f"reward '{env_config.reward}', substeps {trainer.base_env.substeps}"
             + (f", population of {P} learners" if trainer.population else ""))
  out.append(f"  replay buffer {tc.buffer_size:,d} transitions per learner = "
             f"{trainer.buffer_bytes() / 2**20:,.1f} MiB on device; {steps_per_iter:,d} env steps + "
             f"{tc.updates_per_iter} updates x {tc.batch_size} per iteration")
  every = f"{tc.eval_every_s:g}s"
  if tc.eval_every_steps:
    every = (f"{tc.eval_every_steps:,d} env steps"
             + (" (every iteration)" if tc.eval_every_steps <= steps_per_iter else ""))
  out.append(f"  stop: {stop_txt}; budget {f'{budget:,d} env steps' if budget else 'none'}, "
             f"time {f'{max_time_s:g}s' if max_time_s else 'none'}; gait eval every {every} "
             f"({len(trainer.gait.cases)} cases x {tc.eval_episodes} starts); out {out_dir}")
  out.append(f"  devices: {distributed.describe(mesh)}"
             + (f"; {tc.num_envs // mesh.size} robots, {tc.buffer_size // mesh.size:,d} buffer rows and "
                f"{tc.batch_size // mesh.size} samples per update on each" if mesh.size > 1 else ""))
  return out
