"""The benchmark suites: `Bench` runs each suite's rows and keeps every row and error.

One method per suite of benchmarks/run.py (throughput, scaling, cpu, peers, gait, and the
--profile rows alone); `attempt` runs one row, so that a failing row is recorded under `errors`
and the others still run (--fail-fast: raised), and every row and error rewrites --json
atomically (`save`), so a run cut by a timeout keeps what it measured, marked incomplete.
"""
from __future__ import annotations

import json
import os
import time
import traceback

from benchmarks.report import json_default, row_line

# the throughput suite's rows, in the order it runs them (each a function of benchmarks/rows.py)
THROUGHPUT_ROWS = ("ceiling", "ceiling_hold", "env", "env_hold", "rollout", "training")


class Bench:
  def __init__(self, args):
    self.args = args
    self.rows = []
    self.errors = []
    self.t0 = time.perf_counter()
    self.meta = None  # set by main: then every row and error also rewrites --json (a timeout keeps them)

  def say(self, msg: str) -> None:
    print(msg, flush=True)

  def add(self, r) -> None:
    r.setdefault("elapsed_s", time.perf_counter() - self.t0)
    self.rows.append(r)
    self.save(complete=False)
    self.say(row_line(r))

  def save(self, complete: bool) -> None:
    """--json, atomically: every row so far; `complete` is False until the last suite has run."""
    if not (self.args.json and self.meta is not None):
      return
    os.makedirs(os.path.dirname(os.path.abspath(self.args.json)), exist_ok=True)
    tmp = self.args.json + ".tmp"
    with open(tmp, "w") as f:
      json.dump({"meta": dict(self.meta, complete=complete), "rows": self.rows, "errors": self.errors}, f,
                indent=1, default=json_default)
    os.replace(tmp, self.args.json)

  def attempt(self, what: str, fn, *a, **kw):
    try:
      out = fn(*a, **kw)
    except Exception as e:  # one broken row must not lose the others
      if self.args.fail_fast:
        raise
      self.errors.append({"what": what, "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()})
      self.say(f"{what}: FAILED {type(e).__name__}: {str(e)[:300]}")
      self.save(complete=False)
      return None
    for r in (out if isinstance(out, list) else [out]):
      self.add(r)
    return out

  def find(self, row: str, n: int, **match):
    for r in self.rows:
      if r["row"] == row and r.get("num_envs") == n and all(r.get(k) == v for k, v in match.items()):
        return r
    return None

  # --- suites
  def throughput(self, opts):
    """Each of THROUGHPUT_ROWS (or those of --rows) at each --num-envs, then --profile's pieces."""
    from benchmarks import breakdown, rows
    only = self.args.rows or THROUGHPUT_ROWS
    for n in sorted(self.args.num_envs):
      self.say(f"-- throughput, {n} robots")
      for name in THROUGHPUT_ROWS:
        if name in only:
          self.attempt(f"{name} N={n}", getattr(rows, name), n, opts)
      if self.args.profile:
        known = {name: self.find(name, n) for name in ("ceiling", "env", "rollout", "training")}
        self.attempt(f"profile N={n}", breakdown.profile, n, opts, {k: v for k, v in known.items() if v})

  def profile_only(self, opts):
    from benchmarks import breakdown
    for n in sorted(self.args.num_envs):
      known = {name: self.find(name, n) for name in ("ceiling", "env", "rollout", "training")}
      self.attempt(f"profile N={n}", breakdown.profile, n, opts, {k: v for k, v in known.items() if v})

  def scaling(self, opts):
    from benchmarks import breakdown, rows
    import jax
    k = opts.env_steps_per_iter
    for n in sorted(self.args.utd_num_envs):
      self.say(f"-- scaling: update-to-data sweep, {n} robots")
      for f in self.args.utd:
        g = max(1, int(round(f * k)))
        if g == opts.updates_per_iter and self.find("training", n, updates_per_iter=g):
          continue  # measured by the throughput suite
        self.attempt(f"training G={g} N={n}", rows.training, n, opts, updates_per_iter=g)
    n, buf = self.args.memory_num_envs, self.args.memory_buffer
    measured = self.find("training", n, updates_per_iter=opts.updates_per_iter, buffer_size=buf)
    execute = jax.default_backend() != "cpu" or self.args.smoke
    if measured and not self.args.smoke:
      r = {"row": "memory", "num_envs": n, "buffer_size": buf, "state_mib": measured["state_mib"],
           "from": "training row", **{k_: v for k_, v in measured.items() if k_.startswith(("device_", "exe_"))}}
      self.add(r)
    else:
      self.attempt(f"memory N={n} buffer={buf}", breakdown.memory, n, buf, opts, execute and not self.args.smoke)

  def cpu(self, opts):
    import jax
    from benchmarks import native, rows
    self.say("-- cpu: native MuJoCo (mujoco.rollout) and our env on the host CPU")
    for n in self.args.native_num_envs:
      for t in self.args.native_threads:
        self.attempt(f"cpu_native N={n} T={t}", native.native_rollout, n, t,
                     repeats=opts.repeats, min_repeat_s=opts.min_repeat_s, env_config=opts.env_config())
    cpu = jax.devices("cpu")[0]
    for n in self.args.cpu_num_envs:
      same = self.find("env", n) if jax.default_backend() == "cpu" else None
      if same is not None:  # on a CPU-only machine the env row already is this figure
        self.add(dict(same, row="cpu_env", from_row="env", elapsed_s=time.perf_counter() - self.t0))
      else:
        self.attempt(f"cpu_env N={n}", rows.env, n, opts, row="cpu_env", device=cpu)

  def peers(self, opts):
    from benchmarks import peers, rows
    for n in self.args.peer_num_envs:
      self.say(f"-- peers at {n} robots, {self.args.peer_budget:g}s each")
      env_r = self.find("env", n)
      train_r = self.find("training", n, updates_per_iter=opts.updates_per_iter)
      if not self.args.smoke:
        # the step budget handed to Brax comes from these rates (the time budget stops the run):
        # PPO's from the env row, SAC's from the training row, each measured only when it runs
        if "ppo" in self.args.peer_methods:
          env_r = env_r or self.attempt(f"env N={n}", rows.env, n, opts)
        if "sac" in self.args.peer_methods:
          train_r = train_r or self.attempt(f"training N={n}", rows.training, n, opts)
      est_env = env_r["env_steps_per_s"] if env_r else 1e3
      est_train = train_r["env_steps_per_s"] if train_r else 1e3
      self.attempt(f"peers N={n}", peers.run_all, n, self.args.peer_budget, est_env, est_train,
                   num_evals=3 if self.args.smoke else self.args.peer_evals, smoke=self.args.smoke,
                   methods=self.args.peer_methods, gait_episodes=self.args.peer_gait_episodes,
                   seed=opts.seed, ours_start=self.args.peer_ours_start,
                   ours_xla_options=self.args.peer_ours_xla_options,
                   ours_split_iteration=self.args.peer_ours_split_iteration,
                   eval_compile=self.args.peer_eval_compile, say=self.say)

  def gait(self, opts):
    from benchmarks import gait
    import shlex
    self.say(f"-- gait: train.py until the target return, {self.args.time_budget:g}s at most")
    self.attempt("gait", gait.run, self.args.gait_num_envs, self.args.time_budget,
                 target=self.args.gait_target, extra_args=shlex.split(self.args.gait_args),
                 smoke=self.args.smoke, say=self.say)
