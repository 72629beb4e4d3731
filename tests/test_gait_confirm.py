"""The runner's confirming gait eval (issue 56): once an eval passes, the next one runs at the next
iteration on fresh starts, not a whole eval period later; a failed confirmation returns to the period.

A tiny Trainer (4 robots, one env step per iteration) is driven by `runner.run` with its gait eval
replaced by a script of results (no eval compile), evals every 3 iterations by env steps
(`eval_every_steps`, so the schedule is exact, no clock). Before the change the evals came at
iterations 3, 6, 9, 12, 15 for the same script; now the confirmations come right after each pass.
"""
from __future__ import annotations

import json
import os

import jax
import numpy as np
import pytest

from mjx_quad.train import runner, trainer as training
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig

N = 4
ENV_CFG = EnvConfig(fault="FR_knee:free@0..12", episode_steps=4, observe_fault=False)
TD3_CFG = TD3Config(exploration="gaussian", expl_sigma=0.0, actor_hidden=(16, 16), critic_hidden=(16, 16))
TRAIN_CFG = TrainConfig(num_envs=N, env_steps_per_iter=1, updates_per_iter=1, batch_size=8, buffer_size=64,
                        warmup_steps=8, log_every_s=1e9, checkpoint_every_s=1e9, stop_on="gait",
                        gait_consecutive=2, eval_every_s=1e9, eval_every_steps=3 * N, eval_episodes=1,
                        eval_compile_ahead="off", total_steps=40 * N)


class _Scripted:
  """The trainer, its gait eval replaced: call k returns worst-case success script[k] on every case."""

  def __init__(self, trainer, script):
    self._t, self.script, self.calls = trainer, list(script), []

  def __getattr__(self, name):
    return getattr(self._t, name)

  def run_evaluation(self, ts, online=False, starts=0):
    it = int(np.max(jax.device_get(ts.iteration)))
    self.calls.append({"iteration": it, "starts": starts,
                       "keys": np.asarray(self._t.eval_inputs(starts).keys)})  # what the eval would run on
    C = len(self._t.gait.cases)
    ok = np.full(C, self.script.pop(0), np.float32)
    return {"success": ok, "fell": 1.0 - ok, "speed": np.full(C, 0.2, np.float32),
            "drift": np.zeros(C, np.float32), "com_dx": np.zeros(C, np.float32), "com_dy": np.zeros(C, np.float32)}


@pytest.mark.slow
def test_the_runner_confirms_a_pass_at_the_next_iteration_on_fresh_starts(tmp_path, monkeypatch):
  # fail, pass, fail (the confirmation), pass, pass (the confirmation): the gait at the 5th eval
  proxy = _Scripted(training.Trainer(ENV_CFG, TD3_CFG, TRAIN_CFG), [0.5, 0.96, 0.5, 0.97, 1.0])
  monkeypatch.setattr(runner.training, "Trainer", lambda *a, **k: proxy)
  out = str(tmp_path / "run")
  s = runner.run(ENV_CFG, TD3_CFG, TRAIN_CFG, out, quiet=True, max_time_s=600)
  assert s["stop_reason"] == "gait reached", s["stop_reason"]
  # period evals at 3 and 6 (every 12 env steps); 6 passes: its confirmation at 7 (was: 9), which
  # fails, so the period resumes (the next multiple: 9); 9 passes, confirmed at 10 (was: 12)
  assert [c["iteration"] for c in proxy.calls] == [3, 6, 7, 9, 10]
  assert s["iterations"] == 10 and s["result"]["learners"][0]["env_steps_to_gait"] == 10 * N
  # the period's evals run on the fixed starts (starts 0); each confirmation on its own fresh ones
  assert [c["starts"] for c in proxy.calls] == [0, 0, 7, 0, 10]
  fixed = proxy.calls[0]["keys"]
  for c in proxy.calls:
    assert (np.array_equal(c["keys"], fixed)) == (c["starts"] == 0)
  assert not np.array_equal(proxy.calls[2]["keys"], proxy.calls[4]["keys"])
  with open(os.path.join(out, "metrics.jsonl")) as f:
    evals = [r for r in map(json.loads, f) if r.get("eval")]
  assert [r["confirming"] for r in evals] == [False, False, True, False, True]
  assert [r["env_steps"] for r in evals] == [12, 24, 28, 36, 40]
  # the best eval's policy is exported, a confirming eval's as any other's (the last: 100 %)
  with open(os.path.join(out, "policy", "policy.json")) as f:
    meta = json.load(f)
  assert meta["checkpoint"]["iteration"] == 10 and meta["eval"]["min_success"] == 1.0
