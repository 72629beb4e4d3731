"""benchmarks/gpu/slim_tree.sh in a scratch git repository (and recipe_grid.sh with a stub main_job.sh, common.sh with stub tools): what a device call would send (tracked
and untracked-not-ignored files) loses the slimmed folders while they stay on disk, commits are
refused meanwhile, and `off` gives back the index HEAD has (edits made meanwhile kept, unstaged)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "benchmarks", "gpu", "slim_tree.sh")

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def _git(repo, *args, check=True):
  env = dict(os.environ, GIT_AUTHOR_NAME="t", GIT_AUTHOR_EMAIL="t@t", GIT_COMMITTER_NAME="t",
             GIT_COMMITTER_EMAIL="t@t")
  return subprocess.run(["git", *args], cwd=repo, env=env, capture_output=True, text=True, check=check)


def _slim(repo, *args, env=None):
  return subprocess.run(["bash", SCRIPT, *args], cwd=repo, capture_output=True, text=True,
                        env=dict(os.environ, **(env or {})))


def _sent(repo):
  """The files a device call sends: tracked and untracked-not-ignored."""
  return sorted(_git(repo, "ls-files", "-co", "--exclude-standard").stdout.split())


@pytest.fixture
def repo(tmp_path):
  r = tmp_path / "repo"
  for rel, text in {"code.py": "x = 1\n", "docs/a.md": "a\n", "docs/sub/b.png": "b" * 1000,
                    "policies/p/actor.npz": "p" * 500, "keep/c.txt": "c\n"}.items():
    (r / rel).parent.mkdir(parents=True, exist_ok=True)
    (r / rel).write_text(text)
  _git(r, "init", "-q")
  _git(r, "add", "-A")
  _git(r, "commit", "-q", "-m", "init")
  return r


def test_on_leaves_the_folders_out_of_what_travels_and_off_restores_the_index(repo):
  head_index = _git(repo, "ls-files", "-s").stdout
  on = _slim(repo, "on")
  assert on.returncode == 0, on.stdout + on.stderr
  assert _sent(repo) == ["code.py", "keep/c.txt"]
  assert (repo / "docs" / "sub" / "b.png").read_text() == "b" * 1000  # still on disk
  (repo / "code.py").write_text("x = 2\n")
  assert _git(repo, "commit", "-q", "-am", "while slim", check=False).returncode != 0  # refused
  assert "slim_tree" in _slim(repo, "status").stdout and "on" in _slim(repo, "status").stdout
  assert _slim(repo, "on").returncode != 0  # twice: refused
  (repo / "docs" / "a.md").write_text("edited while slim\n")
  off = _slim(repo, "off")
  assert off.returncode == 0, off.stdout + off.stderr
  assert _git(repo, "ls-files", "-s").stdout == head_index
  assert _git(repo, "diff", "--cached", "--name-only").stdout == ""
  assert sorted(_git(repo, "diff", "--name-only").stdout.split()) == ["code.py", "docs/a.md"]
  exclude = (repo / ".git" / "info" / "exclude").read_text()
  assert "slim_tree" not in exclude and "/docs/" not in exclude
  assert not (repo / ".git" / "hooks" / "pre-commit").exists()
  assert _git(repo, "commit", "-q", "-am", "after").returncode == 0


def test_on_refuses_staged_changes_and_unknown_folders(repo):
  (repo / "code.py").write_text("x = 3\n")
  _git(repo, "add", "code.py")
  r = _slim(repo, "on")
  assert r.returncode != 0 and "staged" in r.stdout
  _git(repo, "commit", "-q", "-m", "c")
  r = _slim(repo, "on", env={"SLIM_DIRS": "docs nosuchdir"})
  assert r.returncode != 0 and "nosuchdir" in r.stdout
  assert _sent(repo) == ["code.py", "docs/a.md", "docs/sub/b.png", "keep/c.txt", "policies/p/actor.npz"]
  assert not (repo / ".git" / "hooks" / "pre-commit").exists()


def test_recipe_grid_runs_each_variant_through_main_job_with_its_flags(tmp_path):
  """recipe_grid.sh in a scratch copy whose main_job.sh only records what it was given (and fails
  for a variant named 'bad'): every variant runs, OUT gets grid.tgz with each one's files and
  grid.txt, a failed variant makes the exit status 1 without stopping the others."""
  import tarfile
  gpu = tmp_path / "benchmarks" / "gpu"
  gpu.mkdir(parents=True)
  shutil.copy(os.path.join(ROOT, "benchmarks", "gpu", "recipe_grid.sh"), gpu)
  (gpu / "main_job.sh").write_text('mkdir -p "$OUT"; echo "summary of $OUT" > "$OUT/summary.txt"\n'
                                   'echo "OUT=$OUT SEEDS=$SEEDS MAIN_TIME=$MAIN_TIME EXTRA=$EXTRA" >> "$LOG"\n'
                                   'case "$OUT" in */bad) exit 3;; esac\n')
  out, log, work = tmp_path / "out", tmp_path / "calls.txt", tmp_path / "work"
  def grid(variants, **env):
    return subprocess.run(["bash", "benchmarks/gpu/recipe_grid.sh"], cwd=tmp_path, capture_output=True, text=True,
                          env=dict(os.environ, OUT=str(out), LOG=str(log), VARIANTS=variants, GRID_WORK=str(work), **env))
  r = grid("ctrl:--population 3|bad:--n-step 3|ft:--population 3 --fault FR_knee:locked", MAIN_TIME="90")
  assert r.returncode == 1 and "failed: bad" in r.stdout, r.stdout + r.stderr
  assert log.read_text().splitlines() == [
      f"OUT={work}/ctrl SEEDS=0 MAIN_TIME=90 EXTRA=--population 3",
      f"OUT={work}/bad SEEDS=0 MAIN_TIME=90 EXTRA=--n-step 3",
      f"OUT={work}/ft SEEDS=0 MAIN_TIME=90 EXTRA=--population 3 --fault FR_knee:locked"]
  assert sorted(os.listdir(out)) == ["grid.tgz", "grid.txt"]
  with tarfile.open(out / "grid.tgz") as t:
    names = {os.path.normpath(n) for n in t.getnames()}
  assert {"ctrl.txt", "ft.txt", "bad.txt", "ctrl/summary.txt", "ft/summary.txt"} <= names
  assert "== ft: --population 3 --fault FR_knee:locked (max-time 90 s)" in (out / "grid.txt").read_text()
  log.unlink()
  r = grid("ok:--population 2")
  assert r.returncode == 0 and log.read_text().splitlines() == [f"OUT={work}/ok SEEDS=0 MAIN_TIME=150 EXTRA=--population 2"]
  log.unlink()
  r = grid("ok:--population 2|nocolon")
  assert r.returncode == 2 and "'nocolon' is not name:flags" in r.stdout and not log.exists()
  r = grid("")
  assert r.returncode == 2 and "set VARIANTS" in r.stdout


@pytest.mark.parametrize("with_part", [False, True])
def test_common_sh_ends_with_status_0_so_that_the_work_after_it_runs(tmp_path, with_part):
  """`source benchmarks/gpu/common.sh && <work>`: with python, pip and nvidia-smi stubbed, the work
  runs whether or not the call carries a Warp part (.warpk), and a carried part is stashed first."""
  gpu = tmp_path / "benchmarks" / "gpu"
  gpu.mkdir(parents=True)
  shutil.copy(os.path.join(ROOT, "benchmarks", "gpu", "common.sh"), gpu)
  (gpu / "warp_parts.sh").write_text('echo "stash called: $1" >> "$LOG"\n')
  stubs = tmp_path / "stubs"
  stubs.mkdir()
  for name in ("python", "python3", "nvidia-smi"):
    (stubs / name).write_text("#!/bin/sh\nexit 0\n")
    (stubs / name).chmod(0o755)
  if with_part:
    (tmp_path / ".warp2").mkdir()
  log = tmp_path / "log.txt"
  r = subprocess.run(["bash", "-c", 'source benchmarks/gpu/common.sh > /dev/null && echo "work ran" >> "$LOG"'],
                     cwd=tmp_path, capture_output=True, text=True,
                     env=dict(os.environ, PATH=f"{stubs}:{os.environ['PATH']}", LOG=str(log)))
  assert r.returncode == 0, r.stdout + r.stderr
  assert log.read_text().splitlines() == (["stash called: stash"] if with_part else []) + ["work ran"]


def _stub_run_py(tmp_path):
  """A scratch copy's benchmarks/run.py that logs its arguments (one line per call, to $LOG) and
  writes a peers JSON without rows where --json says (a run.py that failed for seed 3)."""
  bench = tmp_path / "benchmarks"
  (bench / "gpu").mkdir(parents=True, exist_ok=True)
  (bench / "run.py").write_text(
      "import json, os, sys\n"
      "a = sys.argv[1:]\n"
      "open(os.environ['LOG'], 'a').write(' '.join(a) + '\\n')\n"
      "json.dump({'meta': {}, 'rows': []}, open(a[a.index('--json') + 1], 'w'))\n"
      "sys.exit(3 if a[a.index('--seed') + 1] == '3' else 0)\n")
  return dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"],
              MJX_QUAD_TINY="1", LOG=str(tmp_path / "calls.txt"), OUT=str(tmp_path / "out"))


def test_peers_seed_runs_ours_and_ppo_cold_at_its_seed_with_the_extra_arguments(tmp_path):
  env = _stub_run_py(tmp_path)
  shutil.copy(os.path.join(ROOT, "benchmarks", "gpu", "peers_seed.sh"), tmp_path / "benchmarks" / "gpu")
  cache = "/tmp/peers_cache_s2"
  os.makedirs(os.path.join(cache, "stale"), exist_ok=True)  # an earlier run's compiles: emptied
  r = subprocess.run(["bash", "benchmarks/gpu/peers_seed.sh", "--peer-eval-compile", "parallel"], cwd=tmp_path,
                     capture_output=True, text=True, env=dict(env, SEED="2"))
  assert r.returncode == 0, r.stdout + r.stderr
  out = tmp_path / "out"
  assert (tmp_path / "calls.txt").read_text().splitlines() == [
      f"--suite peers --peer-methods ours ppo --smoke --seed 2 --compile-cache {cache} --peer-eval-compile parallel "
      f"--json {out}/peers_s2.json"]
  assert not os.path.exists(os.path.join(cache, "stale")) and (out / "peers_s2.json").exists()
  r = subprocess.run(["bash", "benchmarks/gpu/peers_seed.sh"], cwd=tmp_path, capture_output=True, text=True,
                     env=dict(env, SEED="3", METHODS="ours"))
  assert "peers seed 3: rc 3" in r.stdout, r.stdout + r.stderr  # a failed run says so
  assert (tmp_path / "calls.txt").read_text().splitlines()[-1].startswith("--suite peers --peer-methods ours --smoke")


def test_startup_sweep_gives_each_variant_its_options_and_a_row(tmp_path):
  """startup_xla_options.sh's default variants, each one ours-only peers run with its XLA options
  and run.py arguments (the third field), then summarize_startup's table with a row per variant."""
  env = _stub_run_py(tmp_path)
  for name in ("startup_xla_options.sh", "summarize_startup.py"):
    shutil.copy(os.path.join(ROOT, "benchmarks", "gpu", name), tmp_path / "benchmarks" / "gpu")
  r = subprocess.run(["bash", "benchmarks/gpu/startup_xla_options.sh"], cwd=tmp_path, capture_output=True,
                     text=True, env=env)
  assert r.returncode == 0, r.stdout + r.stderr
  out = tmp_path / "out"
  base = "--suite peers --peer-methods ours --smoke --seed 1 --compile-cache /tmp/startup_cache_"
  assert (tmp_path / "calls.txt").read_text().splitlines() == [
      f"{base}default --json {out}/startup_default.json",
      f"{base}split --peer-ours-split-iteration --json {out}/startup_split.json",
      f"{base}no_triton_gemm --peer-ours-xla-options xla_gpu_enable_triton_gemm=false "
      f"--json {out}/startup_no_triton_gemm.json"]
  table = (out / "startup.md").read_text().splitlines()
  assert [line.split(" | ")[0] for line in table[2:]] == ["| default", "| split", "| no_triton_gemm"]
  (tmp_path / "calls.txt").unlink()
  r = subprocess.run(["bash", "benchmarks/gpu/startup_xla_options.sh"], cwd=tmp_path, capture_output=True,
                     text=True, env=dict(env, VARIANTS="eval_serial"))
  assert (tmp_path / "calls.txt").read_text().splitlines() == [
      f"{base}eval_serial --peer-eval-compile serial --json {out}/startup_eval_serial.json"]
