"""kill -9 a small CPU training run at 10 random moments (at random times from start-up on, and
while it writes a checkpoint or its policy) and resume after each: every resume must succeed,
go on from the newest checkpoint that was complete at the kill (so it loses at most the work of
one checkpoint interval), and the run must end with a loadable checkpoint and policy.

The kills: 3 as a checkpoint write begins, 2 as a policy export begins, 5 at random times in the
first 12 s of a process, one in each fifth of that span (start-up, lock take-over, restore, the
first iterations): every kind of moment that 20 kills drawn uniformly hit (before: 7, 3 and 10),
at half the processes. One tiny configuration and the session's persistent compile cache
(tests/conftest.py) serve all 11 processes, so that a restart loads its compiled iteration instead
of compiling it again.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from mjx_quad.deploy import export
from mjx_quad.train import checkpoint, run_dir

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODES = {"checkpoint": 3, "policy": 2, "time": 5}  # kill moments: as a write begins, or at a time
KILLS = sum(MODES.values())
INTERVAL_S = 1.0  # --checkpoint-every
TIME_KILL_S = 12.0  # 'time' kills: in [0, 12 s] after the start (a resume trains from ~8-10 s on),
# the k-th of n uniform in the k-th n-th of it (in a random order): the span covered by few kills
STEPS_PER_ITER = 4 * 2
ARGS = ["--num-envs", "4", "--batch-size", "16", "--buffer-size", "64", "--warmup-steps", "8",
        "--env-steps-per-iter", "2", "--updates-per-iter", "2", "--episode-steps", "20", "--stop-on", "none",
        "--eval-every", "1e9", "--final-eval", "0", "--keep-checkpoints", "2"]
BUDGET = ["--total-steps", "100000000", "--log-every", "0", "--checkpoint-every", str(INTERVAL_S)]


def _start(out, log, fresh):
  cmd = [sys.executable, os.path.join(ROOT, "train.py")]
  cmd += ARGS + ["--out", out] if fresh else ["--resume", out]
  cmd += BUDGET + ["--compile-cache", os.environ.get("JAX_COMPILATION_CACHE_DIR", "none")]
  with open(log + ".out", "w") as fo, open(log + ".err", "w") as fe:
    return subprocess.Popen(cmd, cwd=ROOT, stdout=fo, stderr=fe, env=dict(os.environ, PYTHONPATH=ROOT))


def _temporaries(out, ck):
  """The temporary directories of checkpoint and policy writes under way (or cut off by a kill)."""
  try:
    return ({("checkpoint", n) for n in os.listdir(ck) if checkpoint.TMP_MARK in n}
            | {("policy", n) for n in os.listdir(out) if n.startswith(".tmp-policy")})
  except FileNotFoundError:
    return set()


def _writing(out, ck, before):
  """'checkpoint' / 'policy' while one is being written (a temporary directory not in `before`)."""
  new = _temporaries(out, ck) - before
  return min(new)[0] if new else None


def _records(out):
  lines = open(os.path.join(out, "metrics.jsonl")).read().splitlines() if os.path.exists(
      os.path.join(out, "metrics.jsonl")) else []
  recs = []
  for l in lines:
    try:
      recs.append(json.loads(l))
    except ValueError:
      recs.append(None)  # a line cut by the kill
  return recs


@pytest.mark.slow
def test_kill_9_at_random_moments_and_resume_after_each(tmp_path):
  rng = np.random.default_rng(53)
  out, ck = str(tmp_path / "run"), str(tmp_path / "run" / "checkpoints")
  modes = [m for m, n in MODES.items() for _ in range(n)]
  modes = [modes[i] for i in rng.permutation(KILLS)]
  slots = iter(rng.permutation(MODES["time"]))  # the time kills' strata of [0, TIME_KILL_S]
  ready_s = 30.0  # start-up to the first checkpoint, measured on the first process
  report, expect, lost = [], None, []
  for i, mode in enumerate(modes):
    log = str(tmp_path / f"p{i}")
    n_before = len(_records(out))
    left = _temporaries(out, ck)  # cut off by the last kill: the resume removes them
    t0 = time.perf_counter()
    p = _start(out, log, fresh=i == 0)
    if i == 0:  # the run must have saved once before its first kill
      while not checkpoint.steps(ck):
        assert p.poll() is None, open(log + ".err").read()[-3000:]
        time.sleep(0.05)
      ready_s = time.perf_counter() - t0
    if mode == "time":
      k = next(slots)
      t_kill = time.perf_counter() + rng.uniform(k, k + 1) * TIME_KILL_S / MODES["time"]
    else:
      t_kill = time.perf_counter() + 120.0
    hit = None
    while time.perf_counter() < t_kill:
      assert p.poll() is None, f"process {i} ended by itself: " + open(log + ".err").read()[-3000:]
      if mode != "time" and _writing(out, ck, left) == mode:
        hit = mode
        break
      time.sleep(0.002)
    p.send_signal(signal.SIGKILL)
    p.wait()
    kill_s = time.perf_counter() - t0
    during = _writing(out, ck, left)  # a write this process began and did not finish
    complete = checkpoint.steps(ck)
    err, so = open(log + ".err").read(), open(log + ".out").read()
    if i > 0:
      assert f"took over the stale lock {os.path.join(out, '.lock')}" in err or kill_s < 2.0, err[-2000:]
    m = re.search(r"resumed from .*/checkpoints/(\d+) \(iteration (\d+)", so)
    if m is not None:  # this process resumed: from the newest checkpoint complete at the last kill,
      # after removing what the kills left unfinished
      assert not (left & _temporaries(out, ck)), (i, left & _temporaries(out, ck))
      skipped = re.findall(r"skipped checkpoint .*/checkpoints/(\d+):", err)
      assert int(m.group(1)) == expect or (skipped and int(m.group(1)) < expect), (i, m.group(0), expect, err)
      assert os.path.isfile(os.path.join(out, "policy", "policy.json")) or not os.path.exists(
          os.path.join(out, "policy.old"))
    # the work this process did past the newest complete checkpoint: at most one interval
    seg = [r for r in _records(out)[n_before:] if r and "iteration" in r]
    newest = complete[0] if complete else None
    past = [r for r in seg if newest is not None and r["iteration"] > newest]
    if len(past) >= 1:
      lost.append(past[-1]["wall_s"] - past[0]["wall_s"])
    report.append((i, mode, hit, during, round(kill_s, 1), newest, m.group(1) if m else None))
    expect = newest
    # after every kill: a checkpoint that restores and a policy that loads (or its previous one as
    # policy.old, which the next resume puts back: an export cut off between its two renames)
    assert complete, report
    pol = os.path.join(out, "policy")
    if os.path.isdir(pol):
      export.load_policy(pol)
    else:
      assert os.path.isdir(pol + ".old") or i == 0, (report, os.listdir(out))
  # the last resume runs to a budget 3 iterations on and exits cleanly
  last = checkpoint.steps(ck)[0]
  r = subprocess.run([sys.executable, os.path.join(ROOT, "train.py"), "--resume", out,
                      "--total-steps", str((last + 3) * STEPS_PER_ITER), "--log-every", "0",
                      "--compile-cache", os.environ.get("JAX_COMPILATION_CACHE_DIR", "none")],
                     cwd=ROOT, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=ROOT), timeout=300)
  assert r.returncode == 0, r.stderr[-3000:]
  assert f"resumed from {ck}/{last} (iteration {last}" in r.stdout
  assert checkpoint.steps(ck)[0] == last + 3
  pol = export.load_policy(os.path.join(out, "policy"))
  assert pol.meta["checkpoint"]["iteration"] == last + 3
  tree, meta, step = checkpoint.restore(ck, _target(out))
  assert step == last + 3 and int(tree["counters"]["iteration"]) == last + 3
  print(f"\n{KILLS} kills: {sum(x[2] == 'checkpoint' for x in report)} as a checkpoint write began, "
        f"{sum(x[2] == 'policy' for x in report)} as a policy export began; unfinished at the kill: "
        f"{sum(x[3] == 'checkpoint' for x in report)} checkpoint, {sum(x[3] == 'policy' for x in report)} "
        f"policy writes; max work lost past the newest checkpoint {max(lost, default=0):.2f} s "
        f"(interval {INTERVAL_S} s); start-up to the first checkpoint {ready_s:.1f} s")
  for row in report:
    print("  ", row)
  assert max(lost, default=0.0) <= INTERVAL_S + 1.0, lost
  assert any(x[3] == "checkpoint" for x in report), "no kill landed inside a checkpoint write"


def _target(out):
  """A checkpoint target of the run's trainer, from shapes only (no compile)."""
  import jax
  from mjx_quad.train import trainer as training
  env, td3_cfg, train = run_dir.load_run_configs(out)
  tr = training.Trainer(env, td3_cfg, train)
  shapes = tr.state_shapes()
  return jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), tr.checkpoint_tree(shapes))
