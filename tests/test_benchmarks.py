"""The benchmark scripts must keep running: a `--smoke` run of every suite writes every row.

The smoke run takes ~1.5 min with a warm compilation cache (benchmarks/run.py --smoke keeps one
in the temp dir) and ~6-8 min cold on 2 CPU cores: almost all of it is MJX/XLA compilation
(brax's SAC and PPO compile their own env steps).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

RATE_ROWS = ("ceiling", "ceiling_hold", "env", "env_hold", "rollout", "training", "cpu_native", "cpu_env", "peer", "gait")
PIECES = ("physics", "env_step", "actor_forward", "noise", "buffer_insert", "update_scan", "rollout",
          "iteration")


def _positive(x) -> bool:
  return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def test_brax_compat_replicates_like_old_jax():
  import jax
  import jax.numpy as jnp
  from benchmarks import brax_compat
  tree = {"a": jnp.arange(3.0), "b": jnp.float32(2.0)}
  rep = brax_compat.device_put_replicated(tree, jax.local_devices()[:1])
  assert rep["a"].shape == (1, 3) and rep["b"].shape == (1,)
  # what brax's _unpmap reads back
  back = jax.tree.map(lambda x: x.addressable_shards[0].data.squeeze(0), rep)
  assert jnp.array_equal(back["a"], tree["a"]) and float(back["b"]) == 2.0
  assert jax.pmap(lambda t: t["a"].sum() + t["b"])(rep).shape == (1,)


def test_table_and_plot_series_from_rows(tmp_path):
  from benchmarks import plot, report
  rows = [{"row": "ceiling", "num_envs": 1024, "env_steps_per_s": 2e5, "compile_s": 3.0, "call_s": 0.04},
          {"row": "training", "num_envs": 1024, "env_steps_per_s": 5e4, "updates_per_iter": 8,
           "updates_per_s": 50.0, "compile_s": 9.0, "call_s": 0.16},
          {"row": "peer", "method": "brax_ppo", "num_envs": 1024, "env_steps_per_s": 1e5,
           "best_return": 3.0, "time_to_common_s": 12.0, "time_to_target_s": None}]
  for r in rows:
    assert report.row_line(r).split()[0] in ("ceiling", "training", "peer:brax_ppo")
  s = plot.series(rows)
  assert s["ceiling: raw mjx.step"] == [(1024, 2e5)] and s["Brax PPO"] == [(1024, 1e5)]
  png = plot.plot({"meta": {"device": "test"}, "rows": rows}, str(tmp_path / "p.png"))
  assert os.path.getsize(png) > 1000


def test_plot_peers_draws_curves_and_rejects_no_peer_rows(tmp_path, capsys):
  from benchmarks import plot_peers

  def peer(method, t_gait):
    curve = [{"t": 5.0 + 10.0 * i, "env_steps": 1000 * i, "eval_return": 4.0 * i, "gait_success": min(1.0, 0.3 * i),
              "gait_mean_success": min(1.0, 0.4 * i), "gait_speed": 0.1 * i, "gait_eval_s": 0.5} for i in range(5)]
    curve[1]["eval_return"] = float("nan")  # as Brax can report
    return {"row": "peer", "method": method, "num_envs": 2048, "env_steps_per_s": 1e5, "wall_s": 50.0,
            "curve": curve, "common_return": 8.0, "time_to_common_s": 25.0, "time_to_gait_s": t_gait,
            "gait_success_level": 0.95}

  src = tmp_path / "peers.json"
  src.write_text(json.dumps({"meta": {"device": "test"}, "errors": [],
                             "rows": [peer("ours_td3", 45.0), peer("brax_sac", None), peer("brax_ppo", None)]}))
  assert plot_peers.main([str(src)]) == 0
  png = tmp_path / "peers_peers.png"
  assert capsys.readouterr().out.strip() == str(png) and png.stat().st_size > 1000
  assert plot_peers.main([str(src), "-o", str(tmp_path / "x.png")]) == 0 and (tmp_path / "x.png").stat().st_size > 1000
  empty = tmp_path / "empty.json"
  empty.write_text(json.dumps({"meta": {}, "rows": [{"row": "env", "num_envs": 4, "env_steps_per_s": 1.0}]}))
  with pytest.raises(SystemExit, match="empty.json has no peer rows"):
    plot_peers.main([str(empty)])
  with pytest.raises(SystemExit, match="cannot read .*missing.json"):
    plot_peers.main([str(tmp_path / "missing.json")])


@pytest.mark.slow
def test_smoke_run_writes_every_row(tmp_path):
  out = tmp_path / "smoke.json"
  env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
  cmd = [sys.executable, os.path.join(ROOT, "benchmarks", "run.py"), "--smoke", "--suite", "all",
         "--profile", "--seed", "3", "--peer-ours-xla-options", "xla_gpu_autotune_level=0", "--peer-eval-compile", "parallel",
         "--peer-ours-split-iteration",
         "--json", str(out)]
  proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
  assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
  result = json.loads(out.read_text())
  assert result["errors"] == []
  meta = result["meta"]
  assert meta["complete"] is True
  for k in ("device", "jax", "mujoco", "mujoco_mjx", "brax", "flax"):
    assert meta[k], k
  rows = result["rows"]
  by_row = {}
  for r in rows:
    by_row.setdefault(r["row"], []).append(r)
  for name in RATE_ROWS + ("profile", "memory"):
    assert name in by_row, f"no {name} row"
  for name in RATE_ROWS:
    for r in by_row[name]:
      assert _positive(r["env_steps_per_s"]), (name, r)
  for name in ("ceiling", "env", "rollout", "training"):
    for r in by_row[name]:
      assert _positive(r["compile_s"]) and _positive(r["call_s"]), (name, r)
  for r in by_row["ceiling_hold"]:  # the PD hold keeps the robots standing (home torso height 0.26 m)
    assert r["finite"] and r["mean_height_m"] > 0.2, r
  for r in by_row["env_hold"]:  # zero actions = PD targets at home: standing, healthy, done only by the time limit
    assert r["finite"] and r["mean_height_m"] > 0.2 and r["fault"] == "none", r
    assert r["fell_rate"] == 0.0 and r["nonfinite_rate"] == 0.0 and r["done_rate"] == r["truncation_rate"], r
  for r in by_row["training"]:
    assert _positive(r["updates_per_s"]) and _positive(r["samples_per_s"]) and math.isfinite(r["critic_loss"])
  assert {r["piece"] for r in by_row["profile"]} == set(PIECES)
  for r in by_row["profile"]:
    assert _positive(r["iter_s"]), r
  assert _positive(by_row["memory"][0]["state_mib"])
  assert {r["method"] for r in by_row["peer"]} == {"ours_td3", "brax_sac", "brax_ppo"}
  assert meta["options"]["seed"] == 3 and {r["seed"] for r in by_row["peer"]} == {3}  # --seed reaches every peer
  for r in by_row["peer"]:
    assert r["evals"] >= 2 and math.isfinite(r["best_return"]) and _positive(r["wall_s"]), r
    _check_peer_gait(r)
  threads = {r["threads"] for r in by_row["cpu_native"]}
  assert 1 in threads
  g = by_row["gait"][0]
  for k in ("total_s", "compile_s", "first_log_s", "env_steps"):
    assert _positive(g[k]), (k, g)
  # the plot script reads what run.py wrote
  subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "plot.py"), str(out)], cwd=ROOT,
                 env=env, check=True, capture_output=True, timeout=120)
  assert (tmp_path / "smoke.png").stat().st_size > 1000


def _check_peer_gait(r):
  """A peer row's gait fields: every eval judged, success a share, time to gait at an eval point."""
  assert r["gait_cases"] == ["FR_knee:free", "none"] and r["gait_success_level"] == 0.95, r
  for p in r["curve"]:
    assert 0.0 <= p["gait_success"] <= p["gait_mean_success"] <= 1.0 and p["gait_eval_s"] > 0, p
    assert 0.0 < p["return_eval_s"] < p["t"], p  # Brax's return eval, timed inside the method's clock
  # --peer-eval-compile parallel reaches every method's yardstick: the gait eval compiled once, beside
  # the first return eval
  assert r["config"]["eval_compile"] == "parallel", r["config"]
  assert r["curve"][0]["gait_compile_s"] > 0 and not any("gait_compile_s" in p for p in r["curve"][1:]), r["curve"]
  assert 0.0 <= r["best_gait_success"] <= 1.0
  t = r["time_to_gait_s"]
  assert t is None or (0.0 <= t <= r["wall_s"] and t in [p["t"] for p in r["curve"]]), r
  if r["method"] == "ours_td3":  # the default recipe, sized for this machine
    rec = r["config"]["recipe"]
    assert rec["preset"] == "fast" and rec["form"] in ("cpu", "gpu") and "max_time_s" in rec["dropped"], rec
    assert r["config"]["train_env"] == "FR_knee:free@0..12", r["config"]
    c = r["config"]  # smoke runs take the GPU's path: the step-0 eval beside the first epoch
    assert c["start"] == "train_first" and c["compile_ahead"] is False, c
    assert c["xla_options"] == ["xla_gpu_autotune_level=0"], c  # run.py --peer-ours-xla-options reaches ours
    assert c["split_iteration"] is True, c  # and --peer-ours-split-iteration: two jits, compiled side by side
    # the start-up's parts: setup before the step-0 eval, the iteration's compile beside it
    assert 0.0 < c["setup_s"] < r["curve"][0]["t"] and 0.0 < c["iteration_compile_s"] < r["wall_s"], c
    assert 0.0 < c["iteration_compile_start_s"] < c["setup_s"], c  # train_first: it compiles beside init


def test_peer_time_to_gait_and_ours_recipe():
  from benchmarks import peer_gait, peer_ours
  from mjx_quad.train import presets
  from mjx_quad.config import EnvConfig
  class G:  # what summary reads of a GaitEval
    cases, episodes = ["FR_knee:free", "none"], 16
  pts = [{"t": 0.0, "gait_success": 0.0, "gait_speed": 0.0}, {"t": 10.0, "gait_success": 0.5, "gait_speed": 0.1},
         {"t": 20.0, "gait_success": 0.95, "gait_speed": 0.2}, {"t": 30.0, "gait_success": 1.0, "gait_speed": 0.21}]
  for i, p in enumerate(pts):
    p["env_steps"] = 1000 * i
  s = peer_gait.summary(pts, G)
  assert s["time_to_gait_s"] == 20.0 and s["best_gait_success"] == 1.0 and s["gait_speed_at_best"] == 0.21
  assert s["env_steps_to_gait"] == 2000
  assert peer_gait.summary(pts[:3][:2], G)["time_to_gait_s"] is None
  assert peer_gait.summary(pts[:3][:2], G)["env_steps_to_gait"] is None
  assert peer_gait.point({"gait/success": 0.5, "gait/speed": 0.1, "eval/episode_reward": 3.0}) == \
      {"gait_success": 0.5, "gait_speed": 0.1}
  common = EnvConfig(episode_steps=50)
  for has_gpu in (False, True):
    env, td3_cfg, tc, rec = peer_ours.ours_configs(common, 64, seed=3, has_gpu=has_gpu)
    o = presets.overrides(presets.DEFAULT, has_gpu)
    assert env.fault == o["env"]["fault"] and env.reward_weights == o["env"]["reward_weights"]
    assert env.episode_steps == 50 and common.fault == "FR_knee:free"  # on top of the common env
    assert td3_cfg.tau == o["td3"]["tau"] and td3_cfg.critic_hidden == o["td3"]["critic_hidden"]
    assert tc.num_envs == 64 and tc.seed == 3 and tc.batch_size == o["train"]["batch_size"]
    assert tc.max_time_s is None and rec["form"] == ("gpu" if has_gpu else "cpu")
    assert set(rec["dropped"]) <= set(peer_ours.NOT_HERE + peer_ours.OBS_FIELDS + peer_ours.TRACK_FIELDS)
    assert "max_time_s" in rec["dropped"]
    # one observation for every method: the preset's path error / hidden flags stay out, and with
    # the path error its track reward (the seed reward's K and fall penalty stay)
    assert (env.observe_fault, env.observe_path, env.history) == (True, False, 0)
    assert o["env"]["reward"] == "track" and rec["dropped"]["reward"] == "track"
    assert (env.reward, env.sway_weight, env.track_sigma, env.lateral_sigma) == ("seed", 0.0, 0.05, None)
    # a common env that observes the path error keeps the preset's track reward
    env_p = peer_ours.ours_configs(dataclasses.replace(common, observe_path=True, observe_fault=False), 64,
                               has_gpu=has_gpu)[0]
    assert (env_p.reward, env_p.sway_weight) == ("track", -5.0) and env_p.observe_path
  assert peer_ours.ours_configs(common, 4, smoke=True, has_gpu=False)[2].batch_size == 16


def test_peer_common_return_lies_above_every_start():
  from benchmarks import peer_curves
  class G:
    cases, episodes = ["FR_knee:free", "none"], 16
  def curve(method, pts):
    c = peer_curves.Curve(method, 2048)
    c.points = [{"t": t, "env_steps": int(100 * t), "eval_return": r, "gait_success": 0.0, "gait_speed": 0.0}
                for t, r in pts]
    return c
  # the H200 run's returns: SAC's best (-64) is below ours' untrained -22, so no common level
  h200 = [curve("ours", [(39.3, -22.2), (82.5, -1.1), (104.6, 24.3)]), curve("sac", [(53.9, -215.0), (140.4, -64.0)]),
          curve("ppo", [(44.2, -221.4), (129.9, 4.0)])]
  rows = peer_curves.compare(h200, 15.0, G)
  assert [r["common_return"] for r in rows] == [None] * 3 and [r["start_return"] for r in rows] == [-22.2, -215.0, -221.4]
  assert "time_to_common_s" not in rows[0] and [r["time_to_target_s"] for r in rows] == [104.6, None, None]
  # every best above every start: the common level is the lowest best, each method's first eval reaching it
  rows = peer_curves.compare([curve("ours", [(10.0, -30.0), (20.0, 5.0), (30.0, 24.0)]),
                        curve("sac", [(15.0, -40.0), (50.0, -5.0), (90.0, 8.0)])], 15.0, G)
  assert [r["common_return"] for r in rows] == [8.0, 8.0] and [r["time_to_common_s"] for r in rows] == [30.0, 90.0]
  # and the env steps at those evals (curve() counts 100 env steps per second)
  assert [r["env_steps_to_common"] for r in rows] == [3000, 9000] and [r["env_steps_to_target"] for r in rows] == [3000, None]


def test_summarize_main_gives_per_seed_rows_and_spread(tmp_path, capsys):
  import importlib.util
  spec = importlib.util.spec_from_file_location("summarize_main", os.path.join(ROOT, "benchmarks/gpu/summarize_main.py"))
  sm = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(sm)
  def walk(fell, v, dx, dy):
    return {"faulty": {"fell": fell, "mean_speed_mps": v, "max_dx_mm": dx, "max_dy_mm": dy}}
  for seed, t, dx in ((0, 90.0, 100.0), (1, None, 300.0), (2, 120.0, 50.0)):
    d = tmp_path / f"s{seed}"
    d.mkdir()
    (d / "result.json").write_text(json.dumps({"stop_reason": "gait reached" if t else "max time 150s reached",
                                               "wall_s": t or 150.0, "learners": [{"time_to_gait_s": t, "env_steps_to_gait": 1}]}))
    (d / "final_eval.json").write_text(json.dumps({"seed-sim": walk(t is None, 0.2, dx, 10.0), "seed-onset": walk(False, 0.2, 5.0, 5.0)}))
  (tmp_path / "s3").mkdir()  # a run cut before it wrote anything
  rows = sm.main(str(tmp_path))
  out = capsys.readouterr().out
  assert rows[3]["stop"] == "no result.json / sweep.json" and rows[3]["seed-sim"] is None
  assert "time to gait s: 105.0 [90.0, 120.0] over 2 (reached 2/4)" in out
  assert "seed-sim max_dx_mm: 100.0 [50.0, 300.0] over 3" in out and "seed 1: max time 150s reached" in out
  assert "FELL 0.200 m/s 300/10 mm" in out
  with pytest.raises(SystemExit, match="no s<seed>"):
    sm.main(str(tmp_path / "s0"))
  # a population (EXTRA="--population 3"): its best learner's row, then every learner and the ranking
  pop = tmp_path / "pop" / "s0"
  pop.mkdir(parents=True)
  learners = [{"learner": i, "seed": i, "config": "(defaults)", "time_to_gait_s": t, "env_steps_to_gait": e}
              for i, (t, e) in enumerate(((80.0, 10), (None, None), (60.0, 8)))]
  (pop / "sweep.json").write_text(json.dumps({
      "stop_reason": "max time 400s reached", "wall_s": 400.0, "best_learner": 2, "learners": learners,
      "ranking": [{"config": "(defaults)", "seeds": [0, 1, 2], "reached": 2,
                   "time_to_gait_s": {"median": 70.0, "min": 60.0, "max": 80.0, "n": 2}}]}))
  rows = sm.main(str(tmp_path / "pop"))
  out = capsys.readouterr().out
  assert rows[0]["time_to_gait_s"] == 60.0  # the best learner's
  assert "learner 1 (seed 1, (defaults)): to gait None s" in out
  assert "config (defaults): time to gait s 70.0 [60.0, 80.0] over 2 (reached 2/3; 3 learners on one card)" in out


def test_summarize_grid_counts_seeds_without_a_gait_as_later_than_the_run(tmp_path, capsys):
  import importlib.util
  spec = importlib.util.spec_from_file_location("summarize_grid", os.path.join(ROOT, "benchmarks/gpu/summarize_grid.py"))
  sg = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(sg)
  run = tmp_path / "s0"
  run.mkdir()
  # 4 learners: config A seeds 0-2 (gait at 2 M / 100 s, 3 M / 130 s, never), config B seed 0 (never)
  gait = [(2_000_000, 100.0), (3_000_000, 130.0), (None, None), (None, None)]
  learners = [{"learner": i, "seed": i % 3, "config": "A" if i < 3 else "B", "env_steps_to_gait": e,
               "time_to_gait_s": t} for i, (e, t) in enumerate(gait)]
  (run / "sweep.json").write_text(json.dumps({"learners": learners}))
  recs = [{"wall_s": 30.0, "env_steps": 500_000}, {"wall_s": 130.0, "env_steps": 3_500_000},
          {"eval": True, "wall_s": 70.0, "env_steps": 1_000_000,
           "learners": [{"min_success": s} for s in (0.96, 0.5, None, 0.0)]},
          {"eval": True, "wall_s": 100.0, "env_steps": 2_000_000,
           "learners": [{"min_success": s} for s in (1.0, 0.95, 0.9, 0.0)]},
          {"wall_s": 150.0, "env_steps": 4_000_000},
          {"eval": True, "wall_s": 160.0, "env_steps": 4_000_000, "learners": [{"min_success": 0.0}] * 4}]
  (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in recs) + "\n")
  rows = {r["config"]: r for r in sg.run_rows("x", str(run))}
  a, b = rows["A"], rows["B"]
  assert (a["met"], a["seeds"], a["learners"], b["met"]) == (2, 3, 4, 0)
  # the median over all 3 seeds, the one without a gait counted as after the run's end
  assert (a["env_steps"]["median"], a["env_steps"]["min"], a["env_steps"]["max"]) == (3e6, 2e6, float("inf"))
  assert a["wall_s"]["median"] == 130.0
  assert (a["first_ok"]["median"], a["first_ok"]["min"]) == (2e6, 1e6)  # 0.95 counts, 0.9 does not
  assert b["env_steps"]["median"] == float("inf")
  assert a["rate_per_learner"] == (4_000_000 - 500_000) / (150.0 - 30.0)  # training records only
  assert "| x | A | 4 | 2/3 | 3.00 M [2.00 M, > 4.00 M] | 130 s [100 s, > 160 s] |" in a["text"]
  assert "> 4.00 M [> 4.00 M, > 4.00 M]" in b["text"]
  with pytest.raises(SystemExit, match="NAME=RUN_DIR"):
    sg.main([str(run)])
  # the plot's lines: per configuration, the median over its seeds of each eval's worst-case success
  c = sg.curves("x", str(run))
  assert list(c) == ["x: A", "x: B"]
  assert c["x: A"] == ([1.0, 2.0, 4.0], [0.5, 0.95, 0.0])  # A's (0.96, 0.5, None->0), (1.0, 0.95, 0.9), zeros
  assert c["x: B"] == ([1.0, 2.0, 4.0], [0.0, 0.0, 0.0])
  png = tmp_path / "grid.png"
  sg.main(["--plot", str(png), f"x={run}"])
  assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_metrics_readers_give_the_same_from_a_gzipped_log(tmp_path):
  """docs/results keeps each run's metrics.jsonl as metrics.jsonl.gz (gzip -9n): summarize_grid,
  summarize_runs and learning_curve read it (named, or in place of a missing metrics.jsonl) as the
  plain file, through benchmarks.jsonl.open_jsonl; neither file: FileNotFoundError naming the path."""
  import gzip
  import importlib.util
  from benchmarks import learning_curve
  from benchmarks.jsonl import open_jsonl

  def script(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, "benchmarks", "gpu", name + ".py"))
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m
  sg, sr = script("summarize_grid"), script("summarize_runs")
  learners = [{"learner": i, "seed": i, "config": "A", "env_steps_to_gait": [2_000_000, None][i],
               "time_to_gait_s": [100.0, None][i]} for i in range(2)]
  recs = [{"wall_s": 30.0, "env_steps": 500_000, "recent_return": [1.0, 2.0], "fall_rate": [0.1, 0.2], "speed": [0.1, 0.1]},
          {"eval": True, "wall_s": 70.0, "env_steps": 1_000_000, "cases": ["none"],
           "learners": [{"min_success": 0.96}, {"min_success": 0.5}],
           "online_learners": [{"min_success": 0.9}, {"min_success": 0.96}]},
          {"wall_s": 130.0, "env_steps": 3_500_000, "recent_return": [3.0, 4.0], "fall_rate": [0.0, 0.1], "speed": [0.2, 0.1]},
          {"wall_s": 20.0, "env_steps": 4_000_000, "recent_return": [5.0, 4.0], "fall_rate": [0.0, 0.0], "speed": [0.2, 0.2]}]
  text = "".join(json.dumps(r) + "\n" for r in recs)
  plain, packed = tmp_path / "plain", tmp_path / "packed"
  for d in (plain, packed):
    d.mkdir()
    (d / "sweep.json").write_text(json.dumps({"learners": learners}))
  (plain / "metrics.jsonl").write_text(text)
  with open(plain / "metrics.jsonl", "rb") as src, gzip.GzipFile(packed / "metrics.jsonl.gz", "wb", 9, mtime=0) as dst:
    dst.write(src.read())
  assert not (packed / "metrics.jsonl").exists()
  want = [r["text"] for r in sg.run_rows("x", str(plain))]
  assert [r["text"] for r in sg.run_rows("x", str(packed))] == want and "| x | A | 2 | 1/2 |" in want[0]
  assert sg.curves("x", str(packed)) == sg.curves("x", str(plain))
  line = sr.averaging_line(str(plain / "metrics.jsonl"))
  assert line.startswith("policy averaging: learner 0:")
  assert sr.averaging_line(str(packed / "metrics.jsonl")) == line
  assert sr.averaging_line(str(tmp_path / "metrics.jsonl")) is None  # no log: no line, as before
  curve = learning_curve.load(str(plain / "metrics.jsonl"))
  assert curve[-1]["cum_wall_s"] == 150.0  # the resumed segment joined on
  for p in (packed / "metrics.jsonl", packed / "metrics.jsonl.gz"):
    assert learning_curve.load(str(p)) == curve
  for missing in (tmp_path / "metrics.jsonl", tmp_path / "metrics.jsonl.gz"):
    with pytest.raises(FileNotFoundError) as e:
      open_jsonl(missing)
    assert str(missing) in str(e.value)
  (packed / "metrics.jsonl.gz").unlink()  # a sweep.json without its log: the missing log is named
  with pytest.raises(FileNotFoundError, match="packed/metrics.jsonl"):
    sg.run_rows("x", str(packed))


def test_summarize_startup_reads_ours_start_up_from_a_peers_json(tmp_path):
  import importlib.util
  spec = importlib.util.spec_from_file_location("summarize_startup",
                                                os.path.join(ROOT, "benchmarks/gpu/summarize_startup.py"))
  ss = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(ss)
  ours = {"row": "peer", "method": "ours_td3", "time_to_target_s": 80.4, "epoch_sps": [100.0, 300.0, 200.0],
          "config": {"setup_s": 8.3, "iteration_compile_s": 46.5,
                     "xla_options": ["xla_gpu_enable_triton_gemm=false", "xla_gpu_autotune_level=1"]},
          "curve": [{"t": 75.0, "env_steps": 0, "eval_return": -261.6, "return_eval_s": 40.8, "gait_eval_s": 24.9},
                    {"t": 80.4, "env_steps": 1_736_704, "eval_return": 23.9}]}
  f = tmp_path / "a.json"
  f.write_text(json.dumps({"meta": {}, "rows": [{"row": "env"}, ours]}))
  line = ss.row("notriton", str(f))
  # training began at setup + compile = 54.8 s (the compile after init: run 17); the rate: the median
  # 250 of the epochs after the first (300, 200), the first (100) trained beside the step-0 eval
  assert line == ("| notriton | xla_gpu_enable_triton_gemm=false, xla_gpu_autotune_level=1 | 8.3 s | 46.5 s | "
                  "54.8 s | 75.0 s | 40.8 s, 24.9 s | 80.4 s, 1.74 M, 23.90 | 80.4 s | 250 |")
  # train_first compiles beside init (from 5.0 s: training from 51.5 s), the gait eval beside the
  # return eval; where the compile ends before init does, init's end
  beside = dict(ours, config=dict(ours["config"], iteration_compile_start_s=5.0, eval_compile="parallel"),
                curve=[dict(ours["curve"][0], gait_eval_s=2.4, gait_compile_s=21.0)] + ours["curve"][1:])
  f.write_text(json.dumps({"rows": [beside]}))
  assert ss.row("b", str(f)) == (
      "| b | xla_gpu_enable_triton_gemm=false, xla_gpu_autotune_level=1; eval compile parallel | 8.3 s | "
      "46.5 s | 51.5 s | 75.0 s | 40.8 s, 2.4 s (its compile 21.0 s beside) | 80.4 s, 1.74 M, 23.90 | 80.4 s | 250 |")
  beside["config"].update(split_iteration=True)
  f.write_text(json.dumps({"rows": [beside]}))
  assert "| b | xla_gpu_enable_triton_gemm=false, xla_gpu_autotune_level=1; eval compile parallel; split iteration |" \
      in ss.row("b", str(f))
  beside["config"].update(iteration_compile_s=2.0)
  f.write_text(json.dumps({"rows": [beside]}))
  assert "| 8.3 s | 2.0 s | 8.3 s |" in ss.row("b", str(f))
  one = dict(ours, epoch_sps=[100.0])
  f.write_text(json.dumps({"rows": [one]}))
  assert ss.row("one", str(f)).endswith("| 80.4 s | 100 * |")  # only the shared epoch: marked
  plain = dict(ours, config={"setup_s": 8.3}, time_to_target_s=None, epoch_sps=[],
               curve=[{"t": 75.0, "env_steps": 0, "eval_return": -261.6}])
  f.write_text(json.dumps({"rows": [plain]}))
  assert ss.row("d", str(f)) == "| d | (XLA defaults) | 8.3 s | - | - | 75.0 s | - | - | - | - |"
  # a failed variant: a row saying so, with as many cells as the others, and the table goes on
  f.write_text(json.dumps({"rows": [{"row": "peer", "method": "brax_ppo"}]}))
  failed = ss.row("p", str(f))
  assert "no ours_td3 peer row" in failed and failed.count("|") == line.count("|")
  for text in ("[1]", "{not json"):
    f.write_text(text)
    assert "is not a run.py peers JSON" in ss.row("p", str(f))
  assert "is not a run.py peers JSON" in ss.row("gone", str(tmp_path / "missing.json"))
  with pytest.raises(SystemExit, match="NAME=JSON"):
    ss.main([str(f)])


def test_ours_start_mode_defaults_to_training_first_on_a_gpu_and_in_smoke_runs():
  from benchmarks import peer_ours
  assert peer_ours.start_mode(None, has_gpu=True) == "train_first"
  assert peer_ours.start_mode(None, smoke=True, has_gpu=False) == "train_first"
  assert peer_ours.start_mode(None, has_gpu=False) == "eval_first"  # the CPU's cores: one compile at a time
  assert peer_ours.start_mode("eval_first", smoke=True, has_gpu=True) == "eval_first"  # named, it stays
  with pytest.raises(ValueError, match="start must be one of .*'sideways'"):
    peer_ours.start_mode("sideways")


def test_yardstick_compiles_its_parts_in_parallel_by_default_on_a_gpu_only():
  from benchmarks import peer_gait
  assert peer_gait.default_compile_parts(None, has_gpu=True) == "parallel"
  assert peer_gait.default_compile_parts(None, has_gpu=False) == "serial"  # the CPU's cores: one at a time
  assert peer_gait.default_compile_parts("serial", has_gpu=True) == "serial"  # named, it stays
  assert peer_gait.default_compile_parts("parallel", has_gpu=False) == "parallel"
  with pytest.raises(ValueError, match="compile_parts must be one of .*'sideways'"):
    peer_gait.default_compile_parts("sideways", has_gpu=True)


def test_peer_evaluator_swap_is_undone():
  from brax.training import acting
  from benchmarks import peer_gait
  original = acting.Evaluator
  with pytest.raises(RuntimeError):
    with peer_gait.evaluators(gait="G"):
      assert acting.Evaluator.func is peer_gait.GaitEvaluator
      assert acting.Evaluator.keywords == {"gait": "G", "compile_parts": "serial"}
      raise RuntimeError
  assert acting.Evaluator is original
  with pytest.raises(ValueError, match="compile_parts must be one of .*'sideways'"):
    with peer_gait.evaluators(gait="G", compile_parts="sideways"):
      pass
  assert acting.Evaluator is original


@pytest.mark.slow
def test_peer_evaluator_compiles_each_eval_once():
  """The yardstick costs the same at every eval: Brax's eval unroll and the gait eval compile at the
  first eval only, although Brax's first eval state is built from an uncommitted key and every later
  one comes out of an eval on committed params (the second eval compiled again before); compiled
  one part after the other or the gait eval beside the return eval, it gives the same values."""
  import threading
  import jax
  import jax.numpy as jnp
  from brax import envs as brax_envs
  from brax.training import acting
  from benchmarks import brax_compat, peer_gait
  from mjx_quad.config import EnvConfig
  ec = EnvConfig(episode_steps=8)
  gait = peer_gait.make_gait(ec, 1)
  wrapped = brax_envs.training.wrap(brax_compat.brax_env(ec), episode_length=ec.episode_steps)
  def make(compile_parts):
    return peer_gait.GaitEvaluator(
        wrapped, lambda p: (lambda obs, key: (p * jnp.ones(obs.shape[:-1] + (12,)), {})),
        num_eval_envs=2, episode_length=ec.episode_steps, action_repeat=1, key=jax.random.PRNGKey(1),
        gait=gait, compile_parts=compile_parts)
  # 'parallel': the gait eval compiles in a thread while the first return eval runs. The return eval
  # is held until that compile has returned (60 s at most), so a serial compile would miss it
  compiled, overlapped = threading.Event(), []
  real_parent, real_compile = acting.Evaluator.run_evaluation, peer_gait.GaitEvaluator.compile_gait

  def held_parent(self, *args, **kw):
    if self.compile_parts == "parallel" and not compiled.is_set():
      overlapped.append(compiled.wait(60.0))
    return real_parent(self, *args, **kw)

  def signalling_compile(self, params):
    exe = real_compile(self, params)
    compiled.set()
    return exe

  dev = jax.local_devices()[0]
  got = {}
  with pytest.MonkeyPatch.context() as mp:
    mp.setattr(acting.Evaluator, "run_evaluation", held_parent)
    mp.setattr(peer_gait.GaitEvaluator, "compile_gait", signalling_compile)
    for mode in ("serial", "parallel"):
      ev, got[mode] = make(mode), []
      for scale in (0.0, 0.1, 0.2):  # params as a method hands them over: uncommitted, then committed
        params = jnp.float32(scale) if scale == 0.0 else jax.device_put(jnp.float32(scale), dev)
        m = ev.run_evaluation(params, {})
        assert 0.0 <= m["gait/success"] <= 1.0
        assert ("gait/compile_s" in m) == (mode == "parallel" and scale == 0.0), (mode, scale, m)
        got[mode].append({k: float(m[k]) for k in ("eval/episode_reward", "gait/success", "gait/speed")})
      assert ev._generate_eval_unroll._cache_size() == 1
      # serial: the jit compiled once; parallel: its one executable serves every eval
      assert ev._gait_run._cache_size() == (1 if mode == "serial" else 0)
  assert overlapped == [True]  # one first eval in parallel mode, its gait compile done beside it
  assert got["parallel"] == got["serial"]  # the same yardstick either way


@pytest.mark.slow
def test_ours_train_first_judges_the_untrained_policy_beside_training():
  """--peer-ours-start train_first: the step-0 eval runs in a thread while ours trains, yet it judges
  the untrained policy (the iteration donates the state it was read from): its return equals the
  eval_first run's step-0 return from the same seed, and its point comes first, at env step 0; the
  iteration compiles from init's shapes, beside init."""
  import threading
  import jax
  from benchmarks import peer_gait, peer_ours
  from mjx_quad.config import EnvConfig
  ec = EnvConfig(episode_steps=8)
  gait = peer_gait.make_gait(ec, 1)
  # train_first's step-0 eval (the one eval off the main thread) is held until ours has run 3 more
  # iterations than an epoch's (or 60 s have passed): the first epoch must train on meanwhile
  steps, more = [0], threading.Event()
  smoke_iters = 2  # run_ours' max(2, ceil(batch 16 / (4 robots x 8 env steps)) + 1) at these sizes
  real_eval = peer_gait.GaitEvaluator.run_evaluation

  def held_eval(self, *args, **kw):
    if threading.current_thread() is not threading.main_thread():
      more.wait(60.0)
    return real_eval(self, *args, **kw)

  # train_first compiles the iteration from init's shapes beside init: init (run, not traced) is held
  # until that compile has returned (60 s at most), which a compile begun after init would miss
  compiled, init_waits = threading.Event(), []

  class HeldInit(peer_ours.Trainer):
    def __init__(self, *args, **kw):
      super().__init__(*args, **kw)
      real_init = self.init

      def init(key):
        if not isinstance(key, jax.core.Tracer):
          init_waits.append(compiled.wait(60.0))
        return real_init(key)
      self.init = init

    def compile_iteration(self, shapes):  # the executable the run trains with, its calls counted
      exe = super().compile_iteration(shapes)
      compiled.set()

      def step(ts):
        steps[0] += 1
        if steps[0] >= smoke_iters + 3:
          more.set()
        return exe(ts)
      return step

  runs = {"eval_first": peer_ours.run_ours(ec, 4, 0.0, gait, num_evals=3, smoke=True, seed=0,
                                           start="eval_first", say=lambda line: None)}
  with pytest.MonkeyPatch.context() as mp:
    mp.setattr(peer_gait.GaitEvaluator, "run_evaluation", held_eval)
    mp.setattr(peer_ours, "Trainer", HeldInit)
    runs["train_first"] = peer_ours.run_ours(ec, 4, 0.0, gait, num_evals=3, smoke=True, seed=0,
                                             start="train_first", say=lambda line: None)
  first, beside = runs["eval_first"], runs["train_first"]
  assert beside.config["start"] == "train_first" and beside.config["compile_ahead"] is False
  assert first.config["start"] == "eval_first" and first.config["compile_ahead"] is True
  assert len(beside.points) == 3 and beside.points[0]["env_steps"] == 0 < beside.points[1]["env_steps"]
  assert more.is_set()  # the step-0 eval was released by training, not by its 60-s timeout
  assert init_waits == [True]  # init ran once, after the iteration had compiled beside it
  assert 0.0 < beside.config["iteration_compile_start_s"] < beside.config["setup_s"]
  # the first epoch trained on while the step-0 eval was held; the second is smoke_iters long
  assert beside.points[1]["env_steps"] >= (smoke_iters + 3) * 4 * 8
  assert first.points[1]["env_steps"] == smoke_iters * 4 * 8
  assert beside.points[2]["env_steps"] - beside.points[1]["env_steps"] == smoke_iters * 4 * 8
  assert [p["t"] for p in beside.points] == sorted(p["t"] for p in beside.points)
  assert beside.points[0]["eval_return"] == pytest.approx(first.points[0]["eval_return"], rel=1e-5, abs=1e-6)
  assert 0.0 < beside.config["iteration_compile_s"] and beside.config["setup_s"] > 0.0
  with pytest.raises(ValueError, match="start must be one of .*'sideways'"):
    peer_ours.run_ours(ec, 4, 0.0, gait, smoke=True, start="sideways")


@pytest.mark.slow
def test_brax_policy_sees_the_gait_evals_observation():
  """The Brax eval env (training.wrap over KeepMetrics(QuadrupedEnv)) hands the policy the same
  observation, at reset and after a step, as the gait eval's own env for its seed-fault case."""
  import jax
  import jax.numpy as jnp
  import numpy as np
  from brax import envs as brax_envs
  from benchmarks import brax_compat, peer_gait
  from mjx_quad.config import EnvConfig
  ec = EnvConfig(episode_steps=50)
  gait = peer_gait.make_gait(ec, 2)
  E = gait.episodes
  keys, fault = gait.inputs.keys[:E], jax.tree.map(lambda x: x[:E], gait.inputs.fault)  # case 0
  assert gait.cases[0] == ec.fault
  wrapped = brax_envs.training.wrap(brax_compat.brax_env(ec), episode_length=ec.episode_steps)
  action = 0.3 * jnp.ones((E, 12))

  def both(keys, fault):
    b = wrapped.reset(keys)
    g = jax.vmap(gait.env.reset)(keys, fault)
    return b.obs, g.obs, wrapped.step(b, action).obs, jax.vmap(gait.env.step)(g, action).obs

  b0, g0, b1, g1 = jax.jit(both)(keys, fault)
  np.testing.assert_array_equal(np.asarray(b0), np.asarray(g0))
  np.testing.assert_array_equal(np.asarray(b1), np.asarray(g1))


def test_json_keeps_every_row_so_far(tmp_path):
  """--json is rewritten (atomically) after every row and error, so a run cut by a timeout keeps
  what it measured, marked incomplete; the final write marks it complete."""
  import argparse
  sys.path.insert(0, ROOT)
  from benchmarks import suites
  out = tmp_path / "b.json"
  bench = suites.Bench(argparse.Namespace(json=str(out), fail_fast=False))
  bench.say = lambda msg: None
  bench.add({"row": "ceiling", "num_envs": 4, "env_steps_per_s": 1.0})
  assert not out.exists()  # no meta yet: nothing to write
  bench.meta = {"device": "cpu"}
  bench.add({"row": "env", "num_envs": 4, "env_steps_per_s": 2.0})
  d = json.loads(out.read_text())
  assert d["meta"]["complete"] is False and [r["row"] for r in d["rows"]] == ["ceiling", "env"]
  bench.attempt("rollout N=4", lambda: 1 / 0)
  d = json.loads(out.read_text())
  assert len(d["rows"]) == 2 and d["errors"][0]["what"] == "rollout N=4" and "ZeroDivisionError" in d["errors"][0]["error"]
  bench.save(complete=True)
  assert json.loads(out.read_text())["meta"]["complete"] is True
  assert not (tmp_path / "b.json.tmp").exists()


def test_peer_seeds_gives_each_methods_spread_and_ratios_within_each_run(tmp_path):
  """Three seeds, one run each: medians count a seed that never got there as later than its run's end;
  ours / PPO is taken within each run, bounded where only one of the two got there."""
  import json
  from benchmarks import peer_seeds
  def row(method, seed, t_target, t_gait, wall, start=None):
    return {"row": "peer", "method": method, "seed": seed, "num_envs": 2048, "budget_s": 180.0,
            "target_return": 20.0, "time_to_target_s": t_target, "time_to_gait_s": t_gait, "wall_s": wall,
            "env_steps_to_target": None if t_target is None else int(1000 * t_target), "env_steps": int(1000 * wall),
            "config": {"start": start} if method == "ours_td3" else {}}
  def run(seed, ours, ppo):
    meta = {"device": "NVIDIA H100", "smoke": False, "options": {"impl": "jax", "seed": seed}}
    return {"meta": meta, "rows": [{"row": "env"}, row("ours_td3", seed, *ours, start="train_first"),
                                   row("brax_ppo", seed, *ppo)]}
  runs = [run(0, (50.0, 40.0, 190.0), (100.0, None, 200.0)),
          run(1, (60.0, 60.0, 190.0), (None, None, 200.0)),
          run(2, (None, None, 190.0), (150.0, 180.0, 200.0))]
  out = peer_seeds.summarize(runs)
  ours, ppo = out["methods"]["ours_td3"], out["methods"]["brax_ppo"]
  assert ours["seeds"] == [0, 1, 2] and ours["time_to_target_s"] == {"median": 60.0, "min": 50.0,
                                                                      "max": float("inf"), "n": 2}
  assert ppo["time_to_target_s"]["median"] == 150.0 and ppo["time_to_gait_s"]["median"] == float("inf")
  assert ours["env_steps_to_target"]["median"] == 60_000
  r = out["ratios"]["brax_ppo"]["time_to_target_s"]
  assert [(x["seed"], x["bound"]) for x in r["seeds"]] == [(0, "="), (1, "<"), (2, ">")]
  assert [x["value"] for x in r["seeds"]] == pytest.approx([0.5, 60.0 / 200.0, 190.0 / 150.0])
  assert r["both"]["median"] == 0.5 and r["both"]["n"] == 1  # only seed 0 has both
  g = out["ratios"]["brax_ppo"]["time_to_gait_s"]
  assert [x["bound"] for x in g["seeds"]] == ["<", "<", ">"] and g["both"] is None
  # over every seed: 0.5, (< 0.30) and (> 1.27) have the median 0.5 whatever the bounds hide;
  # gait (< 0.20), (< 0.30), (> 1.06) leave it in [0, 0.30]
  assert r["all"] == {"low": 0.5, "high": 0.5, "n": 3}
  assert g["all"]["low"] == 0.0 and g["all"]["high"] == pytest.approx(0.3)
  mb = peer_seeds.median_bounds
  assert mb([{"value": 0.4, "bound": "="}, {"value": None, "bound": None}]) == {"low": 0.2, "high": float("inf"), "n": 2}
  assert mb([{"value": 0.7, "bound": ">"}, {"value": 0.5, "bound": "="}, {"value": 0.9, "bound": "="}])["low"] == 0.7
  assert mb([{"value": 0.4, "bound": "="}, {"value": 0.6, "bound": ">"}])["high"] == float("inf")  # > 0.6: no upper end
  with pytest.raises(ValueError, match="no seeds"):
    mb([])
  text = "\n".join(out["text"])
  assert "| ours_td3 | 3 (0, 1, 2) | 60.0 s [50.0 s, > 190.0 s] | 0.06 M [0.05 M, > 0.19 M] |" in text
  assert "seed 1: < 0.30" in text and "seed 2: > 1.27" in text and "0.50 [0.50, 0.50] over the 1 seed(s)" in text
  assert "median over all 3 seeds 0.50 (seed 0" in text and "median over all 3 seeds < 0.30 (seed 0" in text
  # refusals: one-line errors naming what differs
  for bad, message in ((lambda rs: rs[1]["meta"].update(device="NVIDIA H200"), "different devices"),
                       (lambda rs: rs[1]["meta"]["options"].update(impl="warp"), "options \\(other than --seed\\)"),
                       (lambda rs: rs[1]["rows"][1].update(seed=0), "ours_td3 appears twice at seed 0"),
                       (lambda rs: rs[2]["rows"][2].update(budget_s=150.0), "differ in budget_s"),
                       (lambda rs: rs[1]["rows"][1]["config"].update(start="eval_first"), "differ in start"),
                       (lambda rs: rs[1]["rows"][1]["config"].update(xla_options=["xla_gpu_autotune_level=0"]),
                        "differ in xla_options"),
                       (lambda rs: rs[1]["rows"][1]["config"].update(split_iteration=True), "differ in split_iteration"),
                       (lambda rs: rs[2]["meta"].update(xla_flags="--xla_gpu_autotune_level=0"), "different XLA_FLAGS"),
                       (lambda rs: rs[2]["rows"][2]["config"].update(eval_compile="parallel"), "differ in eval_compile")):
    rs = json.loads(json.dumps(runs))
    bad(rs)
    with pytest.raises(ValueError, match=message):
      peer_seeds.summarize(rs)
  rs = json.loads(json.dumps(runs))  # rows from before eval_compile was recorded compiled serially
  rs[0]["rows"][1]["config"]["eval_compile"] = "serial"
  assert peer_seeds.summarize(rs)["ratios"] == out["ratios"]
  with pytest.raises(ValueError, match="none of the runs has a peer row"):
    peer_seeds.summarize([{"meta": runs[0]["meta"], "rows": [{"row": "env"}]}])
  paths = []
  for i, rr in enumerate(runs):
    paths.append(str(tmp_path / f"s{i}.json"))
    (tmp_path / f"s{i}.json").write_text(json.dumps(rr))
  assert peer_seeds.main(paths + ["--json", str(tmp_path / "seeds.json")]) == 0
  assert json.loads((tmp_path / "seeds.json").read_text())["sources"] == paths
  (tmp_path / "bad.json").write_text("[1, 2]")
  with pytest.raises(SystemExit):
    peer_seeds.main([paths[0], str(tmp_path / "bad.json")])


def test_merge_peers_compares_runs_of_two_calls_as_one(tmp_path):
  """ours + SAC in one call, PPO in the next: the merged table's 'common' level is the lowest best of
  all three (not of each call's own pair), and each time_to_common_s is read off that level."""
  import json
  from benchmarks import merge_peers, peer_curves
  class G:
    cases, episodes = ["FR_knee:free", "none"], 16
  def curve(method, pts):
    c = peer_curves.Curve(method, 2048)
    c.points = [{"t": t, "env_steps": int(100 * t), "eval_return": r, "gait_success": 0.0, "gait_speed": 0.0}
                for t, r in pts]
    c.epoch_sps = [1.0, 3.0, 5.0]
    return c
  meta = {"device": "NVIDIA H100", "command": "run.py", "started": "t", "git_commit": "abc", "complete": True}
  a = {"meta": meta, "rows": [{"row": "env", "num_envs": 2048}] + peer_curves.compare(
      [curve("ours", [(10.0, -30.0), (20.0, 9.0), (30.0, 24.0)]), curve("sac", [(15.0, -40.0), (90.0, 12.0)])], 15.0, G)}
  b = {"meta": dict(meta, started="t2"), "rows": peer_curves.compare([curve("ppo", [(12.0, -50.0), (60.0, 2.0), (99.0, 8.0)])], 15.0, G)}
  assert [r["time_to_common_s"] for r in a["rows"][1:]] == [30.0, 90.0]  # each call alone: common 12
  for name, run in (("a", a), ("b", b)):
    (tmp_path / f"{name}.json").write_text(json.dumps(run))
  assert merge_peers.main([str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--json", str(tmp_path / "m.json")]) == 0
  (tmp_path / "bad.json").write_text("{not json")
  r = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "merge_peers.py"), str(tmp_path / "a.json"),
                      str(tmp_path / "bad.json"), "--json", str(tmp_path / "x.json")], capture_output=True, text=True)
  assert r.returncode == 2 and "bad.json is not a benchmarks/run.py JSON" in r.stderr.splitlines()[-1], r.stderr
  assert "Traceback" not in r.stderr and not (tmp_path / "x.json").exists()
  m = json.loads((tmp_path / "m.json").read_text())
  got = {r["method"]: r for r in m["rows"] if r["row"] == "peer"}
  assert {r["common_return"] for r in got.values()} == {8.0}
  assert {k: r["time_to_common_s"] for k, r in got.items()} == {"ours": 20.0, "sac": 90.0, "ppo": 99.0}
  assert {k: r["env_steps_to_common"] for k, r in got.items()} == {"ours": 2000, "sac": 9000, "ppo": 9900}
  assert got["ppo"]["env_steps_per_s"] == 4.0 and got["sac"]["time_to_target_s"] is None  # median of later epochs
  assert [r["row"] for r in m["rows"]].count("env") == 1 and len(m["meta"]["merged_from"]) == 2
  # PPO's first eval above SAC's best: no common level in the merged table, none left from a call's own
  late = {"meta": meta, "rows": peer_curves.compare([curve("ppo", [(12.0, 13.0), (60.0, 14.0)])], 15.0, G)}
  m = merge_peers.merge_runs([a, late])
  assert all(r["common_return"] is None and "time_to_common_s" not in r and "env_steps_to_common" not in r
             for r in m["rows"] if r["row"] == "peer")
  assert [r["best_return"] for r in m["rows"] if r["row"] == "peer"] == [24.0, 12.0, 14.0]
  # a row of an older JSON (no epoch_sps): its rate and compile flag kept, no epoch_sps made up
  old = {k: v for k, v in b["rows"][0].items() if k != "epoch_sps"}
  m = merge_peers.merge_runs([a, dict(b, rows=[dict(old, env_steps_per_s=7.0, sps_includes_compile=False)])])
  ppo = [r for r in m["rows"] if r.get("method") == "ppo"][0]
  assert (ppo["env_steps_per_s"], ppo["sps_includes_compile"], "epoch_sps" in ppo) == (7.0, False, False)
  for key, value, what in (("device", "NVIDIA H200", "devices"), ("host", "other", "machines"),
                           ("smoke", True, "sizes")):
    with pytest.raises(ValueError, match=f"different {what}"):
      merge_peers.merge_runs([a, dict(b, meta=dict(meta, **{key: value}))])
  with pytest.raises(ValueError, match="different budgets"):
    merge_peers.merge_runs([a, dict(b, rows=[dict(b["rows"][0], budget_s=120.0)])])
  with pytest.raises(ValueError, match="appears twice"):
    merge_peers.merge_runs([a, a])


def test_learner_rows_count_flops_and_population(tmp_path):
  from benchmarks import learner
  # batch 1, width 1 by hand: actor 2(72+1+12) = 170, critic 2(84+1+1) = 172;
  # target 170 + 2*172, critic step 3*2*172, actor step (3*170 + 3*172) / 2
  assert learner.update_flops(1, 1, 2) == 170 + 344 + 1032 + 513
  out = tmp_path / "l.json"
  assert learner.main(["--smoke", "--dtype", "float32", "--population", "2", "--json", str(out)]) == 0
  rows = json.loads(out.read_text())["rows"]
  assert [r["population"] for r in rows] == [2]
  for r in rows:
    assert r["samples_per_s"] == pytest.approx(r["updates_per_s"] * 64)
    assert r["updates_per_s"] == pytest.approx(r["population"] * 8 / r["call_s"])
  assert learner.main(["--population", "0"]) == 2


def test_impl_ratio_compares_a_jax_and_a_warp_run_row_by_row(tmp_path):
  """Hand-made runs: warp / jax per row and robot count, each implementation's shares (env / ceiling
  ...), rows of one run only listed; swapped, other-device and other-workload runs refused, other
  repeats accepted; and the stored run-8 pair gives the 2.85x / 3.28x env ratios RESULTS.md has."""
  from benchmarks import impl_ratio
  opts = {"repeats": 3, "min_repeat_s": 0.3, "fault": "random", "impl": "jax", "warp_worlds": 16384, "batch_size": 8192}
  def run(impl, rates, **meta):
    rows = [{"row": row, "num_envs": n, "env_steps_per_s": v, **({"updates_per_iter": 8, "batch_size": 8192}
                                                                  if row == "training" else {})}
            for (row, n), v in rates.items()]
    rows.append({"row": "memory", "num_envs": 4, "state_mib": 1.0})  # not a rate row: ignored
    m = {"device": "NVIDIA H100", "host": "vm", "smoke": False, "command": f"run.py --impl {impl}",
         "started": "t", "git_commit": "abc", "options": dict(opts, impl=impl)}
    m.update(meta)
    return {"meta": m, "rows": rows, "errors": []}
  j = run("jax", {("ceiling", 1024): 125e3, ("env", 1024): 100e3, ("training", 1024): 80e3, ("rollout", 4096): 1.0})
  w = run("warp", {("ceiling", 1024): 400e3, ("env", 1024): 300e3, ("training", 1024): 200e3, ("env", 4096): 9.0})
  res = impl_ratio.compare(j, w)
  assert [(r["row"], r["num_envs"], r["ratio"]) for r in res["ratios"]] == [
      ("ceiling", 1024, 3.2), ("env", 1024, 3.0), ("training", 1024, 2.5)]
  assert [(s["impl"], s["share"], s["value"]) for s in res["shares"]] == [
      ("jax", "env / ceiling", 0.8), ("warp", "env / ceiling", 0.75)]
  assert res["only_jax"] == [["rollout", 4096, None, None]] and res["only_warp"] == [["env", 4096, None, None]]
  assert "| 1,024 | env | 100,000 | 300,000 | 3.00x |" in impl_ratio.table(res)
  assert impl_ratio.compare(j, run("warp", {("env", 1024): 200e3}, options=dict(opts, impl="warp", repeats=5)))
  for a, b, msg in ((w, j, "got impl 'warp' then 'jax'"), (j, run("warp", {}, device="NVIDIA H200"), "different devices"),
                    (j, run("warp", {}, smoke=True), "different sizes"), (j, run("warp", {}, jax="0.11.2"), "jax versions"),
                    (j, run("warp", {}, options=dict(opts, impl="warp", fault="none")), "options differ in fault"),
                    (j, run("warp", {("env", 2048): 1.0}), "share no rate row")):
    with pytest.raises(ValueError, match=msg):
      impl_ratio.compare(a, b)
  bad = tmp_path / "bad.json"
  bad.write_text("{not json")
  (tmp_path / "w.json").write_text(json.dumps(w))
  r = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "impl_ratio.py"), str(bad), str(tmp_path / "w.json")],
                     capture_output=True, text=True)
  assert r.returncode == 2 and f"{bad} is not a benchmarks/run.py JSON" in r.stderr, r.stderr
  (tmp_path / "j.json").write_text(json.dumps(j))
  r = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "impl_ratio.py"), str(tmp_path / "j.json"),
                      str(tmp_path / "w.json"), "--json", str(tmp_path / "ratio.json")], capture_output=True, text=True)
  assert r.returncode == 0 and "| 1,024 | training (G = 8, B = 8192) | 80,000 | 200,000 | 2.50x |" in r.stdout, r.stderr
  assert json.loads((tmp_path / "ratio.json").read_text())["ratios"] == res["ratios"]
  res = os.path.join(ROOT, "benchmarks", "results")
  with open(os.path.join(res, "gpu_h100_throughput_2k_8k_run8.json")) as f, \
       open(os.path.join(res, "gpu_h100_warp_throughput_2k_8k.json")) as g:
    got = {(r["row"], r["num_envs"]): round(r["ratio"], 2) for r in impl_ratio.compare(json.load(f), json.load(g))["ratios"]}
  assert (got["env", 2048], got["env", 8192], got["training", 2048], got["training", 8192]) == (2.85, 3.28, 2.59, 3.21)


def test_throughput_rows_flag_runs_only_the_rows_named(monkeypatch, capsys):
  """--rows training: a run that lacks one row (a timeout cut it) measures that row alone, at every
  --num-envs in order; without --rows every row of THROUGHPUT_ROWS runs."""
  from benchmarks import rows, run, suites
  called = []
  for name in suites.THROUGHPUT_ROWS:
    monkeypatch.setattr(rows, name, lambda n, opts, _name=name: called.append((_name, n)) or [])
  args = run.build_parser().parse_args(["--rows", "training", "--num-envs", "16", "4", "--fail-fast"])
  assert args.rows == ["training"]
  suites.Bench(args).throughput(None)
  assert called == [("training", 4), ("training", 16)]
  called.clear()
  suites.Bench(run.build_parser().parse_args(["--num-envs", "4"])).throughput(None)
  assert called == [(name, 4) for name in suites.THROUGHPUT_ROWS]
  with pytest.raises(SystemExit):
    run.build_parser().parse_args(["--rows", "trainnig"])
  assert "invalid choice: 'trainnig'" in capsys.readouterr().err


@pytest.mark.parametrize("flags, message", [
    (["--num-envs", "64", "0"], "--num-envs 0 is not >= 1"), (["--peer-budget", "-5"], "--peer-budget -5 is not > 0"),
    (["--seed", "-1"], "--seed -1 is not >= 0"), (["--peer-evals", "1"], "--peer-evals 1 is not >= 2"),
    (["--repeats", "0"], "--repeats 0 is not >= 1"),
    (["--peer-ours-xla-options", "xla_gpu_autotune_level=0,autotune"], "'autotune': expected name=value")])
def test_run_refuses_counts_and_budgets_below_their_least(flags, message, capsys):
  """benchmarks/run.py: a one-line usage error naming the flag and its value, before jax starts."""
  from benchmarks import run
  with pytest.raises(SystemExit) as e:
    run.main(flags)
  assert e.value.code == 2 and message in capsys.readouterr().err
