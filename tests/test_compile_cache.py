"""train.py --compile-cache: where the persistent XLA cache goes, its errors, and that jax writes
there (and only there) once it is on: checked in fresh processes, since jax settles whether a
process uses the cache at its first compilation."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import jax
import pytest

import train
from eval_fixtures import load_eval_cli
from mjx_quad.train import compile_cache

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_resolve(monkeypatch, tmp_path):
  monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
  monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
  assert compile_cache.resolve(None) == str(tmp_path / "xdg" / "mjx_quad" / "jax")
  monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "env"))
  assert compile_cache.resolve(None) == str(tmp_path / "env")  # the user's jax setting wins
  assert compile_cache.resolve("none") is None and compile_cache.resolve("None") is None
  monkeypatch.setenv("HOME", str(tmp_path / "home"))
  assert compile_cache.resolve("~/c") == str(tmp_path / "home" / "c")
  with pytest.raises(ValueError, match="''"):
    compile_cache.resolve("  ")


@pytest.fixture
def config_calls(monkeypatch):
  """jax.config.update recorded, not applied (the session's own cache stays as it is)."""
  calls = {}
  monkeypatch.setattr(jax.config, "update", lambda k, v: calls.__setitem__(k, v))
  return calls


def test_named_directory_that_cannot_be_written_is_a_one_line_error(tmp_path, config_calls):
  f = tmp_path / "a_file"
  f.write_text("x")
  with pytest.raises(ValueError, match="a_file") as e:
    compile_cache.enable(str(f))
  assert "\n" not in str(e.value) and config_calls == {}
  assert train.main(["--compile-cache", str(f), "--num-envs", "4"]) == 2  # before anything compiles
  assert load_eval_cli("eval_cli_cache").main(["--policy", "policies/fr_knee_free", "--compile-cache", str(f)]) == 2


def test_unwritable_default_leaves_the_cache_off_with_a_note(monkeypatch, tmp_path, config_calls):
  (tmp_path / "f").write_text("x")
  monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
  monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "f"))  # a file: its mjx_quad/jax cannot be made
  notes = []
  assert compile_cache.enable(None, say=notes.append) is None
  assert config_calls == {"jax_enable_compilation_cache": False}
  assert len(notes) == 1 and "compile cache off" in notes[0]
  d = tmp_path / "ok"
  assert compile_cache.enable(str(d)) == str(d) and d.is_dir()
  assert config_calls == {"jax_enable_compilation_cache": True, "jax_compilation_cache_dir": str(d)}


_PROBE = """
import sys
from mjx_quad.train import compile_cache
print(compile_cache.enable(sys.argv[1]))
import jax, jax.numpy as jnp
print(compile_cache.current())
print(float(jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)(jnp.float32(0.5))))
"""


@pytest.mark.parametrize("off", [False, True])
def test_jax_writes_entries_to_the_named_directory_only(tmp_path, off):
  d, other = tmp_path / "cache", tmp_path / "env_cache"
  env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(other), JAX_PLATFORMS="cpu",
             JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="-1")
  out = subprocess.run([sys.executable, "-c", _PROBE, "none" if off else str(d)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
  assert out.returncode == 0, out.stderr
  lines = out.stdout.split()
  assert abs(float(lines[-1]) - 2.438276) < 1e-5  # 3 sin(0.5) + 1
  assert not (other.exists() and any(other.iterdir()))  # the named setting beats the env's
  if off:
    assert lines[:2] == ["None", "None"] and not d.exists()
  else:
    assert lines[:2] == [str(d), str(d)]
    assert any(p.is_file() for p in d.rglob("*")), "jax wrote no cache entry"


_WARP_PROBE = """
import sys
from mjx_quad.train import compile_cache
from mjx_quad.sim import quiet_import
print(compile_cache.enable(sys.argv[1]))
import warp as wp
quiet_import.warp_init(wp)

@wp.kernel
def twice(x: wp.array(dtype=float)):
  i = wp.tid()
  x[i] = 2.0 * x[i] + 1.0

a = wp.array([0.5, 1.5], dtype=float, device="cpu")
wp.launch(twice, dim=2, inputs=[a], device="cpu")
print(wp.config.kernel_cache_dir)
print(" ".join(str(v) for v in a.numpy()))
"""


@pytest.mark.parametrize("case", ["named", "user_env", "off"])
def test_warp_kernels_go_to_the_cache_directory(tmp_path, case):
  """--impl warp: MuJoCo Warp's compiled kernels land in DIR/warp (one directory to keep or delete),
  a user's $WARP_CACHE_PATH wins, and with 'none' Warp keeps its own default; a kernel compiled
  there runs (2 x + 1)."""
  pytest.importorskip("warp")
  d, user = tmp_path / "cache", tmp_path / "user_warp"
  env = {k: v for k, v in os.environ.items() if k != compile_cache.WARP_ENV_VAR}
  env.update(JAX_PLATFORMS="cpu")
  if case == "user_env":
    env[compile_cache.WARP_ENV_VAR] = str(user)
  elif case == "off":  # Warp's default would be ~/.cache/warp: keep the test's writes in tmp_path
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
  probe = tmp_path / "warp_probe.py"  # warp reads a kernel's source from its file
  probe.write_text(_WARP_PROBE)
  env["PYTHONPATH"] = os.pathsep.join([ROOT] + [p for p in [env.get("PYTHONPATH")] if p])
  out = subprocess.run([sys.executable, str(probe), "none" if case == "off" else str(d)],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
  assert out.returncode == 0, out.stderr
  lines = out.stdout.strip().splitlines()
  assert [float(v) for v in lines[-1].split()] == [2.0, 4.0]
  kernels = os.path.realpath(lines[-2])
  want = {"named": d / "warp", "user_env": user, "off": tmp_path / "xdg" / "warp"}[case]
  assert kernels.startswith(os.path.realpath(want) + os.sep), (kernels, want)
  assert any(p.is_file() for p in pathlib.Path(kernels).rglob("*")), "no kernel file"
  if case != "named":
    assert not (d / "warp").exists()
