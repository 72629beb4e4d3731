"""The end of the main job (`train.py` -> `final_eval.run`): the exported policy's verdict, its
table and final_eval.json, against physics known without the code: the shipped specialist walks
at the target speed within the paper's COM bounds; a policy that outputs zero actions (the PD law
holding the home pose) stands still, which is not a gait."""
from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest

from mjx_quad.train import final_eval

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = os.path.join(REPO, "policies", "fr_knee_free")


def _robot(fell=False, speed=0.2):
  return {"fell": fell, "time_to_fall_s": 1.5 if fell else None, "mean_speed_mps": speed,
          "distance_m": 10 * speed, "lateral_drift_mm": 3.0, "max_dx_mm": 4.0, "max_dy_mm": 2.0}


@pytest.mark.parametrize("faulty, healthy, ok", [
    (_robot(), _robot(), True),
    (_robot(speed=0.239), _robot(speed=0.161), True),    # inside +-20 % of 0.2
    (_robot(speed=0.241), _robot(), False),               # 20.5 % fast
    (_robot(), _robot(speed=0.159), False),               # the healthy robot 20.5 % slow
    (_robot(fell=True), _robot(), False),                 # a fall at the target speed
    (_robot(), _robot(fell=True), False),
    (_robot(speed=-0.2), _robot(), False),                # backwards
])
def test_is_gait_needs_every_robot_up_and_on_speed(faulty, healthy, ok):
  result = {"seed-sim": {"faulty": _robot(), "healthy": _robot()},
            "seed-onset": {"faulty": faulty, "healthy": healthy}}
  assert final_eval.is_gait(result, 0.2) is ok


def test_table_marks_falls_and_the_faulty_robots_path_error():
  rows = final_eval.table({"seed-sim": {"faulty": _robot(fell=True), "healthy": _robot()}})
  assert len(rows) == 2
  assert "FELL at 1.50s" in rows[0] and "|dx| 4 mm |dy| 2 mm" in rows[0]
  assert "walks" in rows[1] and "+0.200 m/s" in rows[1] and "|dx|" not in rows[1]


@pytest.mark.skipif(not os.path.isdir(SHIPPED), reason="policies/fr_knee_free not shipped")
def test_shipped_specialist_is_a_working_gait(tmp_path, capsys):
  out = str(tmp_path / "run")
  result = final_eval.run(SHIPPED, out, backend="mujoco")
  assert json.load(open(os.path.join(out, "final_eval.json"))) == json.loads(json.dumps(result))
  assert list(result) == ["seed-sim", "seed-onset"]
  for robots in result.values():
    for r in robots.values():
      assert not r["fell"] and abs(r["mean_speed_mps"] - 0.2) <= 0.04
  # the seed paper's figures for this scenario: COM deviation <= 8 mm (x) and <= 5 mm (y)
  assert result["seed-sim"]["faulty"]["max_dx_mm"] <= 8 and result["seed-sim"]["faulty"]["max_dy_mm"] <= 5
  text = capsys.readouterr().out
  assert text.count(" walks ") == 4 and "=> a working gait" in text
  assert f"python eval.py --policy {SHIPPED} --scenario seed-sim" in text


@pytest.mark.skipif(not os.path.isdir(SHIPPED), reason="policies/fr_knee_free not shipped")
def test_zero_action_policy_stands_and_is_not_a_gait(tmp_path, capsys):
  pol = str(tmp_path / "zero")
  shutil.copytree(SHIPPED, pol, ignore=shutil.ignore_patterns("eval", "*.png", "*.onnx"))
  z = dict(np.load(os.path.join(pol, "actor.npz"), allow_pickle=False))
  last = max(int(k[len("layer"):].split("_")[0]) for k in z)
  z[f"layer{last}_kernel"][:] = 0.0
  z[f"layer{last}_bias"][:] = 0.0
  np.savez(os.path.join(pol, "actor.npz"), **z)
  result = final_eval.run(pol, str(tmp_path / "run"), backend="mujoco")
  healthy = result["seed-sim"]["healthy"]
  assert not healthy["fell"] and abs(healthy["mean_speed_mps"]) < 0.02  # the PD hold: standing still
  assert not final_eval.is_gait(result, 0.2)
  assert "=> NOT a working gait yet" in capsys.readouterr().out
