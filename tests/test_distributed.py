"""Multi-device training (mjx_quad.train.distributed) on 4 fake CPU devices.

The fake devices need XLA_FLAGS=--xla_force_host_platform_device_count=4 before jax starts,
so everything that uses them runs in subprocesses; this process (and the rest of the suite)
keeps its single device. The equality check (tests/_distributed_check.py) is started first
and runs beside the train.py runs, to keep the wall time down on a small machine.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FOUR = "--xla_force_host_platform_device_count=4"
TINY = ["--num-envs", "8", "--batch-size", "16", "--buffer-size", "64", "--env-steps-per-iter", "2",
        "--updates-per-iter", "2", "--episode-steps", "10", "--warmup-steps", "8", "--log-every", "0",
        "--checkpoint-every", "1e9", "--final-eval", "0"]  # the final eval of a policy is tested in test_final_eval.py


def _env(devices: int):
  env = dict(os.environ, PYTHONPATH=ROOT, JAX_PLATFORMS="cpu")
  flags = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                   if not f.startswith("--xla_force_host_platform_device_count"))
  env["XLA_FLAGS"] = f"{flags} {FOUR}".strip() if devices == 4 else flags
  return env


def _train(*args, devices: int, check: bool = True):
  r = subprocess.run([sys.executable, os.path.join(ROOT, "train.py"), *args], cwd=ROOT,
                     capture_output=True, text=True, env=_env(devices))
  if check:
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
  return r


@pytest.fixture(scope="module")
def equality_check():
  """The sharded-vs-unsharded comparison, started in the background at first use."""
  proc = subprocess.Popen([sys.executable, os.path.join(ROOT, "tests", "_distributed_check.py")], cwd=ROOT,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(4))
  yield proc
  if proc.poll() is None:
    proc.kill()
    proc.communicate()


@pytest.mark.slow
def test_train_cli_on_4_devices_resumes_on_1(tmp_path, equality_check):
  out = str(tmp_path / "run4")
  r = _train("--devices", "4", *TINY, "--total-steps", "32", "--out", out, devices=4)
  assert "devices: 4 of 4 cpu device(s)" in r.stdout, r.stdout
  from mjx_quad.train import checkpoint  # noqa: E402  (jax in this process: 1 device, unaffected)
  assert checkpoint.latest_step(os.path.join(out, "checkpoints")) == 2
  lines = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl"))]
  assert lines[-1]["env_steps"] == 32 and lines[-1]["iteration"] == 2
  assert lines[-1]["td3/critic_loss"] > 0  # the sharded update ran
  assert os.path.isfile(os.path.join(out, "policy", "policy.json"))

  # a copy whose config says save_buffer: its checkpoints would hold 4 per-device rings, so a
  # 1-device resume must refuse with a clear message (checked on the meta, before any array)
  refused = str(tmp_path / "run4_buffer")
  shutil.copytree(out, refused)
  with open(os.path.join(refused, "config.json")) as f:
    cfg = json.load(f)
  cfg["train"]["save_buffer"] = True
  with open(os.path.join(refused, "config.json"), "w") as f:
    json.dump(cfg, f)
  p = subprocess.Popen([sys.executable, os.path.join(ROOT, "train.py"), "--resume", refused, "--devices", "1",
                        "--total-steps", "48"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True, env=_env(1))

  # the 4-device checkpoint restores on 1 device (no fake devices) and training goes on
  r = _train("--resume", out, "--total-steps", "48", "--log-every", "0", "--devices", "1", "--final-eval", "0", devices=1)
  assert "devices: 1 of 1 cpu device(s)" in r.stdout, r.stdout
  assert "resumed from" in r.stdout and "iteration 2" in r.stdout, r.stdout
  lines = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl"))]
  assert lines[-1]["env_steps"] == 48 and lines[-1]["iteration"] == 3
  assert checkpoint.latest_step(os.path.join(out, "checkpoints")) == 3

  _, err = p.communicate(timeout=300)
  last = err.strip().splitlines()[-1]
  assert p.returncode == 2 and last.startswith("error: ") and "Traceback" not in err, err[-2000:]
  assert "'buffer_shards' differs (saved 4, now 1)" in last and "--devices" in last, last


@pytest.mark.slow
def test_bad_device_counts_give_one_line_errors(tmp_path):
  cases = ((["--devices", "0"], "--devices 0"), (["--devices", "5"], "--devices 5"),
           (["--num-envs", "6", "--devices", "4"], "num_envs 6"))
  procs = [(subprocess.Popen([sys.executable, os.path.join(ROOT, "train.py"), *args, "--total-steps", "8",
                              "--out", str(tmp_path / f"never{i}")], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=_env(4)), args, needle)
           for i, (args, needle) in enumerate(cases)]
  lasts = []
  for i, (p, args, needle) in enumerate(procs):
    _, err = p.communicate(timeout=300)
    last = err.strip().splitlines()[-1]
    assert p.returncode == 2, (args, err[-1000:])
    assert last.startswith("error: ") and needle in last, (args, err[-1000:])
    assert "Traceback" not in err, err[-1000:]
    assert not os.path.exists(tmp_path / f"never{i}"), "a refused run left a directory behind"
    lasts.append(last)
  assert "only 4 cpu device(s)" in lasts[1] and "devices 4" in lasts[2], lasts


@pytest.mark.slow
def test_sharded_iteration_equals_unsharded(equality_check):
  out, err = equality_check.communicate(timeout=900)
  assert equality_check.returncode == 0 and out.strip().endswith("OK"), out[-2000:] + err[-4000:]
  facts = json.loads(out.strip().splitlines()[-2])
  assert facts["state_leaves"] > 100 and facts["collectives"]["all-reduce"] > 0
