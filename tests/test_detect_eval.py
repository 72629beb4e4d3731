"""Measuring the fault detector (mjx_quad.detect.measure, `eval.py --detect`).

* `score` on hand-made detections whose right answer is worked out below;
* `evaluate` on test_detect's synthetic one-joint signals (numpy, < 1 s);
* `eval.py --detect` end to end: native MuJoCo (24 + 1 robots x 1 s, with --matrix, ~5 s) and MJX
  (slow, ~20 s of compile: 24 + 1 robots x 2 s, the same batch shape and length as test_eval's
  `--matrix --episodes 1 --duration 2`, so one compile serves both in a session), and its
  one-line errors.
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

from mjx_quad.detect import detector as detect, measure as detect_eval
from mjx_quad.sim import robot

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from eval_fixtures import load_eval_cli, policy_dir  # noqa: E402
from test_detect import META, synthetic  # noqa: E402

DT = 0.025


eval_cli = load_eval_cli("eval_cli_detect")


@pytest.fixture(scope="session")
def detect_policy_dir(tmp_path_factory) -> str:
  """policies/fr_knee_free if shipped, else a fixture policy (as test_eval's eval_policy_dir)."""
  return policy_dir(str(tmp_path_factory.mktemp("detect_policy")))


def _det(joint, kind, t):
  return detect.Detection(joint=joint, kind=kind, t_detect=t, joint_name=robot.JOINT_NAMES[joint])


def _fell(T, fall_at=None):
  f = np.zeros(T + 1, bool)
  if fall_at is not None:
    f[fall_at:] = True
  return f


# ============================================================================ scoring by hand
def test_conditions_cover_every_joint_and_kind_with_onsets_in_range():
  conds = detect_eval.conditions(seed=5, episodes=3, onset_range=(0.5, 5.0))
  assert len(conds) == 3 * 12 * 2
  names = [(c["joint"], c["kind"]) for c in conds]
  assert sorted(set(names)) == sorted((j, k) for j in range(12) for k in ("free", "locked"))
  assert all(names.count(n) == 3 for n in set(names))
  assert all(0.5 <= c["onset"] <= 5.0 for c in conds)
  assert conds[0]["spec"] == f"FR_abd:free@{conds[0]['onset']:g}"


def test_score_hand_made_case():
  """Four 6 s fault episodes and two 10 s healthy ones, control step 25 ms:
    fault 0  FR_knee (2) free,   onset 1.0: FR_knee free at 1.05      -> correct, delay 0.05
    fault 1  FR_abd (0) locked,  onset 2.0: FR_abd locked at 1.5      -> false alarm before onset, miss
    fault 2  FL_knee (5) free,   onset 1.0: FL_knee free at 1.3       -> too late (> 200 ms): miss
    fault 3  FL_knee (5) locked, onset 1.0: FL_hip (4) locked at 1.1  -> wrong joint: miss
    healthy 0  up 10 s, alarm at 3.0                                  -> false alarm
    healthy 1  falls at sample 160 (4.0 s), alarm at 5.0 (after the fall) -> not counted
  Healthy time: fault episodes before onset 1 + 2 + 1 + 1 = 5 s, healthy 10 + 4 = 14 s: 19 s.
  2 false alarms / (19 / 3600 h) = 378.95 per robot-hour; accuracy 1/4, free 1/2, locked 0/2."""
  Tf, Th = 240, 400
  data = {
      "control_dt": np.float64(DT),
      "fault_joint": np.array([2, 0, 5, 5]), "fault_kind": np.array([0, 1, 0, 1]),
      "fault_onset": np.array([1.0, 2.0, 1.0, 1.0]),
      "fault_fell": np.stack([_fell(Tf)] * 4), "healthy_fell": np.stack([_fell(Th), _fell(Th, 160)]),
  }
  fault_dets = [[_det(2, "free", 1.05)], [_det(0, "locked", 1.5), _det(0, "locked", 2.1)],
                [_det(5, "free", 1.3)], [_det(4, "locked", 1.1), _det(5, "locked", 1.15)]]
  healthy_dets = [[_det(7, "free", 3.0), _det(8, "free", 4.0)], [_det(1, "locked", 5.0)]]
  r = detect_eval.score(data, fault_dets, healthy_dets)
  assert r["episodes"] == 4 and r["healthy_episodes"] == 2
  assert r["accuracy"] == pytest.approx(0.25)
  assert r["accuracy_per_kind"] == pytest.approx({"free": 0.5, "locked": 0.0})
  assert r["mean_delay_s"] == pytest.approx(0.05) and r["median_delay_s"] == pytest.approx(0.05)
  assert r["p95_delay_s"] == pytest.approx(0.05)
  assert r["false_alarms"] == 2
  assert r["healthy_robot_hours"] == pytest.approx(19 / 3600)
  assert r["false_alarms_per_robot_hour"] == pytest.approx(2 * 3600 / 19)
  assert [e["episode"] for e in r["false_alarm_events"]] == ["fault 1", "healthy 0"]
  pc = r["per_condition"]
  assert len(pc) == 24
  assert pc["FR_knee:free"] == {"n": 1, "accuracy": 1.0, "mean_delay_s": pytest.approx(0.05), "misses": []}
  assert pc["FR_abd:locked"]["accuracy"] == 0.0 and "false alarm before onset" in pc["FR_abd:locked"]["misses"][0]
  assert pc["FL_knee:free"]["accuracy"] == 0.0 and pc["FL_knee:free"]["misses"] == ["FL_knee:free@+0.300"]
  assert pc["FL_knee:locked"]["misses"] == ["FL_hip:locked@+0.100"]
  assert pc["RL_knee:free"] == {"n": 0, "accuracy": 0.0, "mean_delay_s": None, "misses": []}
  assert "FR_knee:free" in detect_eval.table(r)


def test_score_fall_before_onset_and_no_healthy_time():
  """A fault episode that falls at 0.5 s, before its 2 s onset, walked healthy 0.5 s; with no
  healthy episodes that is all the healthy time: 0.5 s, no alarm -> 0 per robot-hour."""
  data = {"control_dt": np.float64(DT), "fault_joint": np.array([3]), "fault_kind": np.array([1]),
          "fault_onset": np.array([2.0]), "fault_fell": np.stack([_fell(240, 20)])}
  r = detect_eval.score(data, [[]], [])
  assert r["healthy_robot_hours"] == pytest.approx(0.5 / 3600) and r["false_alarms_per_robot_hour"] == 0.0
  assert r["accuracy"] == 0.0 and r["per_condition"]["FL_abd:locked"]["misses"] == ["none"]
  assert r["mean_delay_s"] is None
  r = detect_eval.score({"control_dt": np.float64(DT)} | {k: np.zeros(0) for k in
                        ("fault_joint", "fault_kind", "fault_onset")}, [], [])
  assert r["false_alarms_per_robot_hour"] is None
  assert "- per robot-hour" in detect_eval.table(r)


def test_evaluate_runs_the_detector_on_synthetic_signals():
  """test_detect's FR_knee free from 1.0 s (3 s signals): detected within 200 ms (test_detect
  checks that); its healthy twin gives no alarm. Healthy time 1.0 + 3.0 s."""
  f, h = synthetic(2, "free"), synthetic(seed=1)
  T = f["action"].shape[0]
  data = {"control_dt": np.float64(DT), "fault_joint": np.array([2]), "fault_kind": np.array([0]),
          "fault_onset": np.array([1.0]), "fault_fell": np.zeros((1, T + 1), bool),
          "healthy_fell": np.zeros((1, T + 1), bool)}
  for g, tr in (("fault", f), ("healthy", h)):
    for k in ("joint_pos", "joint_vel", "action"):
      data[f"{g}_{k}"] = tr[k][None]
  r = detect_eval.evaluate(data, META)
  assert r["accuracy"] == 1.0 and 0 < r["mean_delay_s"] <= 0.2
  assert r["false_alarms"] == 0 and r["healthy_robot_hours"] == pytest.approx(4.0 / 3600)
  assert r["config"]["persist"] == detect.DetectorConfig().persist


# ============================================================================ eval.py --detect
def _main(capsys, *argv):
  rc = eval_cli.main(list(argv))
  cap = capsys.readouterr()
  return rc, cap.out, cap.err


DETECT_KEYS = {"accuracy", "accuracy_per_kind", "per_condition", "mean_delay_s", "median_delay_s", "p95_delay_s",
               "false_alarms", "healthy_robot_hours", "false_alarms_per_robot_hour", "config", "policy",
               "backend", "seed", "episodes", "healthy_episodes", "onset_s", "duration_s", "definitions"}


def _check_detect_json(out, backend, duration, lo, hi, policy):
  with open(os.path.join(out, "detect.json")) as f:
    m = json.load(f)
  assert DETECT_KEYS <= set(m), DETECT_KEYS - set(m)
  assert m["backend"] == backend and m["seed"] == 0 and m["policy"] == os.path.abspath(policy)
  assert m["episodes"] == 24 and m["healthy_episodes"] == 1 and m["episodes_per_condition"] == 1
  assert m["onset_s"] == [lo, hi] and m["duration_s"] == pytest.approx(duration)
  assert set(m["per_condition"]) == {f"{j}:{k}" for j in robot.JOINT_NAMES for k in ("free", "locked")}
  assert all(c["n"] == 1 for c in m["per_condition"].values())
  assert round(24 * m["accuracy"]) == pytest.approx(24 * m["accuracy"])
  # healthy time: 24 fault episodes before onsets in [lo, hi] + one healthy episode, at most
  assert 0 < m["healthy_robot_hours"] <= (24 * hi + duration) / 3600 + 1e-12
  assert m["false_alarms_per_robot_hour"] == pytest.approx(m["false_alarms"] / m["healthy_robot_hours"])
  assert m["config"]["persist"] == 2 and len(m["config"]["scale"]) == 12
  return m


def test_eval_cli_detect_native_with_matrix(detect_policy_dir, tmp_path, capsys):
  """--detect --matrix: each writes its own file; no scenario run."""
  out = str(tmp_path / "det")
  rc, stdout, err = _main(capsys, "--policy", detect_policy_dir, "--detect", "--matrix", "--backend", "mujoco",
                          "--episodes", "1", "--healthy-episodes", "1", "--duration", "1",
                          "--onset", "0.3..0.6", "--out", out)
  assert rc == 0, err
  _check_detect_json(out, "mujoco", 1.0, 0.3, 0.6, detect_policy_dir)
  assert "FR_knee:free" in stdout and "per robot-hour" in stdout
  assert os.path.isfile(os.path.join(out, "matrix.json"))
  assert not os.path.exists(os.path.join(out, "metrics.json"))


@pytest.mark.slow
def test_eval_cli_detect_mjx(detect_policy_dir, tmp_path, capsys):
  out = str(tmp_path / "det_mjx")
  rc, stdout, err = _main(capsys, "--policy", detect_policy_dir, "--detect", "--episodes", "1",
                          "--healthy-episodes", "1", "--duration", "2", "--onset", "0.5..1.5", "--out", out)
  assert rc == 0, err
  _check_detect_json(out, "mjx", 2.0, 0.5, 1.5, detect_policy_dir)


@pytest.mark.parametrize("args, bad", [
    (["--healthy-episodes", "0"], "--healthy-episodes must be >= 1, got 0"),
    (["--onset", "20"], "20"),                      # after the policy's 10 s episode
    (["--duration", "1"], "0.5..5"),                # the default onsets run past a 1 s episode
    (["--onset", "1..x"], "1..x"),
])
def test_detect_bad_arguments_give_one_line_errors(tmp_path, detect_policy_dir, capsys, args, bad):
  rc, _, err = _main(capsys, "--policy", detect_policy_dir, "--detect", "--out", str(tmp_path / "o"), *args)
  assert rc == 2
  assert err.startswith("error:") and bad in err and err.count("\n") == 1, err


def test_a_policys_own_detector_weights_are_used(detect_policy_dir, tmp_path, capsys):
  """POLICY/detector_weights.npz replaces the package's classifier: here the package's weights
  with alarm levels no log-odds reach, so nothing is flagged, which the shipped levels would not
  give on 24 fault episodes; --detector-weights names a file explicitly."""
  import shutil
  from mjx_quad.detect import net as detect_net
  pol = str(tmp_path / "pol")
  shutil.copytree(detect_policy_dir, pol)
  own = os.path.join(pol, detect.POLICY_WEIGHTS)
  detect_net.save(own, dict(detect_net.load(detect_net.WEIGHTS), threshold=np.array([1e9, 1e9], np.float32)))
  assert detect.weights_for(pol) == own and detect.weights_for(detect_policy_dir) == detect_net.WEIGHTS
  args = ["--detect", "--backend", "mujoco", "--episodes", "1", "--healthy-episodes", "1", "--duration", "1",
          "--onset", "0.3..0.6"]
  for policy, extra, name in ((pol, [], own), (detect_policy_dir, ["--detector-weights", own], own),
                              (pol, ["--detector-weights", detect_net.WEIGHTS], detect_net.WEIGHTS)):
    out = str(tmp_path / f"det{len(extra)}{policy == pol}")
    rc, _, err = _main(capsys, "--policy", policy, *args, *extra, "--out", out)
    assert rc == 0, err
    with open(os.path.join(out, "detect.json")) as f:
      m = json.load(f)
    assert m["config"]["weights"] == name
    silent = name == own
    assert (m["accuracy"] == 0 and m["false_alarms"] == 0) if silent else m["accuracy"] > 0, (name, m["accuracy"])


@pytest.mark.parametrize("content, bad", [(b"junk", "not an npz of plain arrays"), (None, "No such file")])
def test_bad_detector_weights_give_one_line_errors(tmp_path, detect_policy_dir, capsys, content, bad):
  path = str(tmp_path / "w.npz")
  if content is not None:
    with open(path, "wb") as f:
      f.write(content)
  rc, _, err = _main(capsys, "--policy", detect_policy_dir, "--detect", "--detector-weights", path,
                     "--out", str(tmp_path / "o"))
  assert rc == 2 and err.startswith("error:") and path in err and bad in err and err.count("\n") == 1, err
  rc, _, err = _main(capsys, "--policy", detect_policy_dir, "--detector-weights", path, "--out", str(tmp_path / "o"))
  assert rc == 2 and "needs --detect" in err and err.count("\n") == 1, err
