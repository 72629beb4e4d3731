"""One process per run directory (mjx_quad/train/run_lock.py): train.py and eval.py --out hold
DIR/.lock; a second process is refused at once naming the holder; a dead holder's lock is taken
over, and said."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from mjx_quad.train import run_lock

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = dict(os.environ, PYTHONPATH=ROOT)
HOLDER = ("import sys, time; from mjx_quad.train import run_lock; "
          "run_lock.acquire(sys.argv[1], 'train'); print('held', flush=True); time.sleep(600)")


def _holder(directory):
  """A process that holds `directory`'s lock until killed (it says 'held' once it does)."""
  p = subprocess.Popen([sys.executable, "-c", HOLDER, directory], cwd=ROOT, env=ENV,
                       stdout=subprocess.PIPE, text=True)
  assert p.stdout.readline().strip() == "held"
  return p


def _kill9(p):
  p.send_signal(signal.SIGKILL)
  p.wait()


def test_a_second_holder_is_refused_naming_pid_and_host_and_a_dead_ones_lock_is_taken_over(tmp_path):
  d = str(tmp_path / "run")
  p = _holder(d)
  try:
    rec = json.loads(open(os.path.join(d, ".lock")).read())
    assert rec["pid"] == p.pid and rec["host"] == socket.gethostname() and rec["what"] == "train"
    with pytest.raises(run_lock.RunLocked) as e:
      run_lock.acquire(d, "train", say=lambda m: None)
    msg = str(e.value)
    assert f"pid {p.pid}" in msg and socket.gethostname() in msg and "\n" not in msg
  finally:
    _kill9(p)
  # the kernel dropped its flock; its record names a pid that is gone: taken over, and said
  said = []
  run_lock.acquire(d, "train", say=said.append)
  try:
    assert len(said) == 1 and f"took over the stale lock" in said[0] and f"pid {p.pid}" in said[0] \
        and "which is gone" in said[0], said
    assert json.loads(open(os.path.join(d, ".lock")).read())["pid"] == os.getpid()
    run_lock.acquire(d, "train", say=said.append)  # re-entrant within a process
    run_lock.release(d)
  finally:
    run_lock.release(d)
  # a clean release empties the record: the next holder has nothing to take over
  assert open(os.path.join(d, ".lock")).read() == ""
  said = []
  with run_lock.hold(d, "eval", say=said.append):
    assert said == []
  # a directory the lock made, with nothing written into it, goes with its lock (a refused run
  # leaves nothing behind); one with anything else in it stays
  fresh = str(tmp_path / "new" / "run")
  with run_lock.hold(fresh, "train"):
    assert os.path.isfile(os.path.join(fresh, ".lock"))
  assert not os.path.exists(fresh) and os.path.isdir(tmp_path / "new")
  with run_lock.hold(fresh, "train"):
    open(os.path.join(fresh, "config.json"), "w").close()
  assert sorted(os.listdir(fresh)) == [".lock", "config.json"]


def test_train_cli_refuses_a_second_run_on_one_directory_in_under_2_s(tmp_path):
  out = str(tmp_path / "dup")
  first = subprocess.Popen([sys.executable, os.path.join(ROOT, "train.py"), "--out", out, "--num-envs", "4",
                            "--final-eval", "0", "--quiet"], cwd=ROOT, env=ENV,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
  try:
    lock = os.path.join(out, ".lock")
    t_end = time.time() + 30
    while time.time() < t_end and not (os.path.exists(lock) and os.path.getsize(lock) > 0):
      time.sleep(0.05)
    assert json.loads(open(lock).read())["pid"] == first.pid
    for argv in (["--out", out], ["--resume", out]):
      t0 = time.perf_counter()
      r = subprocess.run([sys.executable, os.path.join(ROOT, "train.py"), *argv, "--final-eval", "0"],
                         cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
      took = time.perf_counter() - t0
      assert r.returncode == 2, r.stderr[-2000:]
      lines = r.stderr.strip().splitlines()
      assert len(lines) == 1 and f"pid {first.pid}" in lines[0] and socket.gethostname() in lines[0], lines
      assert took < 2.0, f"refused after {took:.2f} s"
    assert first.poll() is None  # the first run was left alone
  finally:
    _kill9(first)
  # kill -9 left the lock file with a dead pid: the next train.py takes it over and says so
  # (here it then stops: the killed run saved nothing to resume)
  r = subprocess.run([sys.executable, os.path.join(ROOT, "train.py"), "--resume", out], cwd=ROOT, env=ENV,
                     capture_output=True, text=True, timeout=120)
  assert f"took over the stale lock {os.path.join(out, '.lock')} of pid {first.pid}" in r.stderr, r.stderr[-2000:]


def test_eval_cli_refuses_a_second_eval_into_one_out(tmp_path):
  out = str(tmp_path / "ev")
  p = _holder(out)  # what a running eval.py --out holds (eval.py takes it before anything else)
  try:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, os.path.join(ROOT, "eval.py"), "--policy", str(tmp_path / "nowhere"),
                        "--out", out], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
    took = time.perf_counter() - t0
    assert r.returncode == 2 and f"pid {p.pid}" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert took < 2.0, took
  finally:
    _kill9(p)
  # without a holder the same command goes past the lock (to the missing policy)
  r = subprocess.run([sys.executable, os.path.join(ROOT, "eval.py"), "--policy", str(tmp_path / "nowhere"),
                      "--out", out], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
  assert r.returncode == 2 and "took over the stale lock" in r.stderr and "nowhere" in r.stderr, r.stderr
  # in-process (eval.main, as tests call it): the lock is let go when main returns
  sys.path.insert(0, ROOT)
  import eval as eval_cli
  assert eval_cli.main(["--policy", str(tmp_path / "nowhere"), "--out", out]) == 2
  assert open(os.path.join(out, ".lock")).read() == ""  # released, its record cleared
  p = _holder(out)  # so another process can take it at once
  _kill9(p)
