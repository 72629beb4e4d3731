"""XLA compile options of the trainer's own jits (`TrainConfig.xla_options`, `--xla-options`)."""
from __future__ import annotations

import os

import jax
import pytest

from mjx_quad import xla_options
from mjx_quad.train import distributed, trainer as training
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.train.flags import _xla_options

TINY = dict(num_envs=4, env_steps_per_iter=2, updates_per_iter=2, batch_size=16, buffer_size=64,
            warmup_steps=8, eval_episodes=1)
ENV = EnvConfig(fault="FR_knee:free@0.1", episode_steps=6)


def test_parse_types_values_as_xla_wants_them():
  assert xla_options.parse(()) == {}
  got = xla_options.parse(["xla_gpu_enable_triton_gemm=false", "--xla_gpu_autotune_level=0",
                           "xla_gpu_memory_limit_slop_factor=95", "xla_dump_to=/tmp/a=b"])
  assert got == {"xla_gpu_enable_triton_gemm": False, "xla_gpu_autotune_level": 0,
                 "xla_gpu_memory_limit_slop_factor": 95, "xla_dump_to": "/tmp/a=b"}
  assert type(got["xla_gpu_autotune_level"]) is int and type(got["xla_gpu_enable_triton_gemm"]) is bool
  assert xla_options.parse(["xla_x=TRUE", "xla_y=0.5"]) == {"xla_x": True, "xla_y": 0.5}
  assert xla_options.parse(["xla_dump_to='5'", 'xla_z="true"']) == {"xla_dump_to": "5", "xla_z": "true"}


@pytest.mark.parametrize("entries, needle", [
    (["xla_gpu_autotune_level"], "'xla_gpu_autotune_level': expected name=value"),
    (["xla_gpu_autotune_level="], "expected name=value"),
    (["autotune=0"], "'autotune' is not an XLA option name"),
    (["xla_a=1", "xla_a=2"], "'xla_a' given twice"),
    ("xla_a=1", "got the string 'xla_a=1'"),
])
def test_parse_names_the_bad_entry(entries, needle):
  with pytest.raises(ValueError, match="^" + ".*" + needle.replace("(", r"\(")) as e:
    xla_options.parse(entries)
  assert needle in str(e.value) and "\n" not in str(e.value)


def test_check_turns_xla_refusals_into_one_line_errors():
  xla_options.check({})  # nothing to check
  # a GPU option is a valid option on every backend: accepted on the CPU too
  xla_options.check({"xla_gpu_enable_triton_gemm": False, "xla_gpu_autotune_level": 0})
  for bad, needle in (({"xla_gpu_autotune_levl": 0}, "xla_gpu_autotune_levl"),
                      ({"xla_gpu_autotune_level": "fast"}, "'fast' is not a valid int32")):
    with pytest.raises(ValueError) as e:
      xla_options.check(bad)
    assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_train_config_and_flag_refuse_a_malformed_entry():
  assert TrainConfig().xla_options == ()
  assert TrainConfig(xla_options=["xla_gpu_autotune_level=0"]).xla_options == ("xla_gpu_autotune_level=0",)
  hash(TrainConfig(xla_options=["xla_gpu_autotune_level=0"]))  # a list given: still hashable
  with pytest.raises(ValueError, match="'autotune=0'"):
    TrainConfig(xla_options=("autotune=0",))
  assert _xla_options("xla_gpu_enable_triton_gemm=false, xla_gpu_autotune_level=0") == (
      "xla_gpu_enable_triton_gemm=false", "xla_gpu_autotune_level=0")
  import argparse
  with pytest.raises(argparse.ArgumentTypeError, match="'triton'"):
    _xla_options("triton")


def _carries_options(fn, *args) -> bool:
  """JAX refuses compiler options on a jit traced inside another trace: that refusal tells a jit
  built with options from one built without (its error names `compiler_options`)."""
  try:
    jax.make_jaxpr(fn)(*args)
  except ValueError as e:
    if "compiler_options" in str(e):
      return True
    raise
  return False


def test_trainer_compiles_its_own_jits_with_the_options(tmp_path):
  """The options reach the compile of the trainer's init (XLA dumps it where xla_dump_to says, with
  the debug options it compiled with), iteration and gait eval, and the sharded jits of
  `distributed.shard`; XLA's refusal of an option stops the Trainer before any compile of its own."""
  dump = str(tmp_path / "dump")
  tc = TrainConfig(**TINY, xla_options=(f"xla_dump_to={dump}", "xla_gpu_autotune_level=0"))
  tr = training.Trainer(ENV, TD3Config(), tc)
  assert tr.compiler_options == {"xla_dump_to": dump, "xla_gpu_autotune_level": 0}
  ts = tr.init(jax.random.PRNGKey(0))
  names = os.listdir(dump)
  init_files = [n for n in names if "jit__init" in n]
  assert init_files, names
  opts = [n for n in init_files if n.endswith(".debug_options")]
  assert opts and "xla_gpu_autotune_level: 0" in open(os.path.join(dump, opts[0])).read()
  assert _carries_options(tr.iteration, ts)
  assert _carries_options(tr.evaluate, *tr.evaluation_spec(ts), tr.gait.inputs)
  # without options: XLA's defaults, and the same jits trace inside another jit
  plain = training.Trainer(ENV, TD3Config(), TrainConfig(**TINY))
  assert plain.compiler_options is None
  assert not _carries_options(plain.init, jax.random.PRNGKey(0))
  # the sharded jits of a 1-device mesh keep them
  sharded = training.Trainer(ENV, TD3Config(), tc, num_shards=1)
  distributed.shard(sharded, distributed.make_mesh(1))
  assert _carries_options(sharded.iteration, ts) and _carries_options(sharded.init, jax.random.PRNGKey(0))
  with pytest.raises(ValueError, match="xla_gpu_autotune_levl"):
    training.Trainer(ENV, TD3Config(), TrainConfig(**TINY, xla_options=("xla_gpu_autotune_levl=0",)))
