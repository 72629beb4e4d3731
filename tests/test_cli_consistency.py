"""The CLIs agree (issue 57): one range syntax (lo..hi; lo,hi with a deprecation note), the same
spelling for the flags train.py, eval.py and benchmarks/run.py share, a run header that names the
robot and the observation kind, the GPU-install warning, and eval.py --video's GL choice and its
red failed joint. No compilation: parsers, small functions and one native render."""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import types

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import eval as eval_cli  # noqa: E402
import train as train_cli  # noqa: E402
from benchmarks import run as bench_run  # noqa: E402
from mjx_quad.config import EnvConfig  # noqa: E402
from mjx_quad.train import flags  # noqa: E402


# ----------------------------------------------------------------------------- ranges
def test_range_lo_dot_dot_hi_and_the_deprecated_comma(capsys):
  assert flags.parse_range("0..5") == (0.0, 5.0)
  assert flags.parse_range("0.5..0.5") == (0.5, 0.5)
  assert capsys.readouterr().err == ""
  assert flags.parse_range("0,5") == (0.0, 5.0)
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and "deprecated" in err[0] and "0..5" in err[0]
  for bad in ("5..0", "a..b", "1..2..3", "", "3"):
    with pytest.raises(ValueError, match="lo..hi"):
      flags.parse_range(bad)
  assert flags.parse_range("3", allow_single=True) == 3.0
  assert flags.parse_range("1..2", allow_single=True) == (1.0, 2.0)


def test_train_random_onset_takes_both_spellings(capsys):
  p = train_cli.build_parser()
  assert p.parse_args(["--random-onset", "0..5"]).onset_range_s == (0.0, 5.0)
  assert p.parse_args(["--random-onset", "1,4"]).onset_range_s == (1.0, 4.0)
  assert "deprecated" in capsys.readouterr().err
  with pytest.raises(SystemExit):
    p.parse_args(["--random-onset", "5..1"])
  assert "lo..hi" in capsys.readouterr().err


# ----------------------------------------------------------------------------- shared flags
def _options(parser):
  return set(parser._option_string_actions)


def test_shared_flags_have_one_spelling():
  train, ev, bench = (_options(p) for p in (train_cli.build_parser(), eval_cli.build_parser(),
                                             bench_run.build_parser()))
  for flag in ("--seed", "--robot", "--compile-cache"):
    assert flag in train and flag in ev and flag in bench, flag
  for flag in ("--num-envs", "--impl"):
    assert flag in train and flag in bench, flag
  for flag in ("--out", "--quiet"):
    assert flag in train and flag in ev, flag
  a = bench_run.build_parser().parse_args(["--compile-cache", "/tmp/c"])
  b = bench_run.build_parser().parse_args(["--cache-dir", "/tmp/c"])  # the old spelling still works
  assert a.cache_dir == b.cache_dir == "/tmp/c"


# ----------------------------------------------------------------------------- run header
def test_run_header_names_the_robot_spec_and_file():
  from mjx_quad.train.run_header import robot_header
  assert robot_header(EnvConfig()) == "robot 'quadruped' (models/quadruped.xml, built in)"
  go2 = robot_header(dataclasses.replace(EnvConfig(), robot="go2"))
  assert go2 == "robot 'go2' (spec models/go2/go2.json, MJCF go2.xml)"


# ----------------------------------------------------------------------------- GPU install
def _smi(stdout, rc=0):
  return lambda cmd, **kw: types.SimpleNamespace(returncode=rc, stdout=stdout)


def test_cpu_jax_on_a_gpu_machine_warns_once_with_the_install_command():
  which = lambda name: "/usr/bin/nvidia-smi"  # noqa: E731
  w = train_cli.cpu_jax_on_a_gpu_machine("cpu", which=which, run=_smi("GPU 0: NVIDIA H100 80GB HBM3 (UUID: x)\n"))
  assert w and w.startswith("warning:") and "\n" not in w and 'pip install -e ".[cuda]"' in w
  assert train_cli.cpu_jax_on_a_gpu_machine("gpu", which=which, run=_smi("GPU 0: H100\n")) is None
  assert train_cli.cpu_jax_on_a_gpu_machine("cpu", which=lambda n: None, run=_smi("GPU 0\n")) is None
  assert train_cli.cpu_jax_on_a_gpu_machine("cpu", which=which, run=_smi("", rc=9)) is None  # no driver

  def boom(cmd, **kw):
    raise OSError("no")
  assert train_cli.cpu_jax_on_a_gpu_machine("cpu", which=which, run=boom) is None


def test_the_cuda_extra_is_jax_cuda12_within_the_jax_pins():
  import tomllib
  with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
    proj = tomllib.load(f)["project"]
  jax_pin = next(d for d in proj["dependencies"] if d.startswith("jax>") or d.startswith("jax<"))
  (cuda,) = proj["optional-dependencies"]["cuda"]
  assert cuda.startswith("jax[cuda12]") and cuda[len("jax[cuda12]"):] == jax_pin[len("jax"):]


# ----------------------------------------------------------------------------- video
def test_pick_gl_egl_then_osmesa_only_when_the_user_has_not_chosen(monkeypatch):
  monkeypatch.delitem(sys.modules, "mujoco", raising=False)  # mujoco not yet imported
  env = {}
  assert eval_cli.pick_gl(env, find_library=lambda n: "lib" + n) == "egl" and env["MUJOCO_GL"] == "egl"
  env = {}
  assert eval_cli.pick_gl(env, find_library=lambda n: "libOSMesa" if n == "OSMesa" else None) == "osmesa"
  assert env["MUJOCO_GL"] == "osmesa"
  assert eval_cli.pick_gl({}, find_library=lambda n: None) is None
  for chosen in ({"MUJOCO_GL": "glfw"}, {"DISPLAY": ":0"}):
    env = dict(chosen)
    assert eval_cli.pick_gl(env, find_library=lambda n: "x") is None and env == chosen


RENDER = r"""
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
import mujoco
from mjx_quad.evaluate import video
from mjx_quad.sim import robot
m = mujoco.MjModel.from_xml_path(robot.DEFAULT_MODEL)
q = np.tile(m.key_qpos[0], (4, 1))
q[:, 0] += 0.05 * np.arange(4)  # every frame differs (a GIF writer merges equal ones)
try:
  plain = video.render_video(sys.argv[2] + "/plain", m, q, fps=20.0)
  red = video.render_video(sys.argv[2] + "/red", m, q, fps=20.0, failed=[("FR_knee", 0.1)])
except RuntimeError as e:
  print("video skipped:", e); sys.exit(0)
print(plain, red)
"""


def _frames(path):
  if path.endswith(".gif"):
    from PIL import Image, ImageSequence
    return np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(Image.open(path))])
  import imageio.v2 as imageio
  return np.asarray(imageio.mimread(path))


def test_video_marks_the_failed_joint_red_from_its_onset(tmp_path):
  """In a fresh process with MUJOCO_GL=egl: frames before the onset equal the unmarked video's,
  after it the knee's geoms are red (strongly red pixels appear); no GL: the one-line reason."""
  p = subprocess.run([sys.executable, "-c", RENDER, ROOT, str(tmp_path)], capture_output=True, text=True,
                     env=dict(os.environ, MUJOCO_GL="egl"), timeout=240)
  assert p.returncode == 0, p.stderr
  if p.stdout.startswith("video skipped:"):
    assert "no off-screen OpenGL context" in p.stdout and "MUJOCO_GL" in p.stdout
    pytest.skip("no off-screen GL here")
  plain, red = (_frames(f) for f in p.stdout.split())
  assert plain.shape == red.shape and len(red) == 4

  def reds(frame):
    f = frame[..., :3].astype(int)
    return int(((f[..., 0] > 150) & (f[..., 1] < 70) & (f[..., 2] < 70)).sum())
  # before the onset (frames at 0 and 0.05 s) the same picture (to a lossy codec's rounding)
  assert np.abs(plain[:2].astype(int) - red[:2].astype(int)).mean() < 2
  assert reds(red[3]) > reds(plain[3]) + 10 and reds(red[2]) > reds(plain[2]) + 10
