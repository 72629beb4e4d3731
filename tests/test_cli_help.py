"""Every command-line script prints its --help (exit 0): argparse formats help strings with %, so a
stray '%' in one help text crashes `--help` (a bug `train.py --help` had)."""
from __future__ import annotations

import glob
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _is_cli(path: str) -> bool:
  with open(path) as f:
    text = f.read()
  return "__main__" in text and "argparse" in text


SCRIPTS = ["train.py", "eval.py"] + sorted(
    os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, "benchmarks", "*.py"))
    + glob.glob(os.path.join(ROOT, "benchmarks", "gpu", "*.py")) if _is_cli(p))


def test_every_script_prints_its_help():
  env = dict(os.environ, JAX_PLATFORMS="cpu")
  procs = {s: subprocess.Popen([sys.executable, os.path.join(ROOT, s), "--help"], cwd=ROOT, env=env, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE) for s in SCRIPTS}
  assert {"train.py", "eval.py", "benchmarks/run.py", "benchmarks/ship_policy.py"} <= set(procs)
  outs = {}
  try:
    for s, p in procs.items():
      outs[s], err = p.communicate(timeout=120)
      assert p.returncode == 0 and "usage:" in outs[s], (s, err[-1500:])
      assert "Traceback" not in err, (s, err[-1500:])
  finally:
    for p in procs.values():
      p.kill()
  help_train = outs["train.py"]
  for flag in ("--curriculum", "--fault-balance", "--population", "--sweep", "--preset", "--stop-on", "--impl"):
    assert flag in help_train, flag
  # --sweep's help lists the per-learner fields by hand (train.py --help imports no jax): every
  # field of mjx_quad/agent/hparams.py must be named there
  from mjx_quad.agent import hparams
  sweep_help = " ".join(help_train.rsplit("--sweep SPEC", 1)[1].split("--seeds", 1)[0].split())
  for name in hparams.NAMES:
    assert f" {name} " in sweep_help, name
