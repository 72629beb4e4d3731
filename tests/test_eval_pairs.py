"""The double-fault matrix (mjx_quad/evaluate/pairs.py, `eval.py --double`).

Counts by hand: 12 joints, 3 per leg; pairs of joints on different legs = (12 * 9) / 2 = 54, x 2 x 2
kinds = 216. Leg pairs: front (FR, FL) 1, rear (RR, RL) 1, side 2, diagonal 2; each leg pair holds
3 x 3 = 9 joint pairs, so a relation has 9 x 4 kind combinations x its leg pairs conditions:
front 36, rear 36, side 72, diagonal 72; kinds: free+free = locked+locked = 54, free+locked = 108.
"""
from __future__ import annotations

import collections
import json
import os

import numpy as np
import pytest

from mjx_quad.evaluate import pairs as eval_pairs
from mjx_quad.sim import faults, robot
from eval_fixtures import load_eval_cli, policy_dir

DT = 0.025


@pytest.fixture(scope="module")
def eval_policy_dir(tmp_path_factory) -> str:
  return policy_dir(str(tmp_path_factory.mktemp("pairs_policy")))


def test_pair_conditions_counted_by_hand():
  conds = eval_pairs.pair_conditions()
  assert len(conds) == 216 and len(set(conds)) == 216
  rel = collections.Counter(eval_pairs.pair_class(c).split(":")[0] for c in conds)
  kinds = collections.Counter(eval_pairs.pair_class(c).split(":")[1] for c in conds)
  assert rel == {"front": 36, "rear": 36, "side": 72, "diagonal": 72}
  assert kinds == {"free+free": 54, "free+locked": 108, "locked+locked": 54}
  assert eval_pairs.pair_class((robot.joint_index("FR_knee"), "locked", robot.joint_index("RL_hip"), "free")) \
      == "diagonal:free+locked"
  assert eval_pairs.pair_class((robot.joint_index("FL_abd"), "free", robot.joint_index("RL_knee"), "free")) \
      == "side:free+free"
  for c in conds:
    a, ka, b, kb = c
    assert a < b and robot.JOINT_NAMES[a][:2] != robot.JOINT_NAMES[b][:2]
    f = faults.parse(eval_pairs.pair_spec(c))  # the spec names exactly this double fault
    assert np.flatnonzero(np.asarray(f.free) | np.asarray(f.locked)).tolist() == [a, b]
    assert bool(np.asarray(f.free)[a]) == (ka == "free") and bool(np.asarray(f.locked)[b]) == (kb == "locked")


def test_pair_faults_layout_and_onsets():
  conds = eval_pairs.pair_conditions()[:3]
  on = eval_pairs.pair_onsets((1.0, 3.0), seed=2, episodes=4)
  assert on.shape == (4, 2) and np.all((on >= 1.0) & (on <= 3.0)) and on[:, 0].tolist() != on[:, 1].tolist()
  assert np.array_equal(on, eval_pairs.pair_onsets((1.0, 3.0), seed=2, episodes=4))
  assert np.all(eval_pairs.pair_onsets(0.5, seed=2, episodes=3) == np.float32(0.5))
  f = eval_pairs.pair_faults(conds, on)
  assert f.free.shape == (16, 12)
  assert not f.free[:4].any() and not f.locked[:4].any() and np.isinf(f.onset_s[:4]).all()  # healthy first
  for s, (a, ka, b, kb) in enumerate(conds, start=1):
    for e in range(4):
      r = s * 4 + e
      failed = np.flatnonzero(f.free[r] | f.locked[r]).tolist()
      assert failed == [a, b]
      assert f.free[r, a] == (ka == "free") and f.locked[r, b] == (kb == "locked")
      assert f.onset_s[r, a] == on[e, 0] and f.onset_s[r, b] == on[e, 1]
      assert np.isinf(np.delete(f.onset_s[r], [a, b])).all()


@pytest.mark.parametrize("args", [["--double"], ["--scenario", "seed-sim", "--double"], ["--matrix", "--double"]])
def test_double_cli_refuses_an_onset_past_the_episode_before_any_run(eval_policy_dir, tmp_path, capsys, args):
  out = tmp_path / "never"
  rc = load_eval_cli().main(["--policy", eval_policy_dir, *args, "--onset", "20", "--out", str(out)])
  err = capsys.readouterr().err.strip().splitlines()
  assert rc == 2 and err[-1].startswith("error: ") and "--onset 20" in err[-1], err
  assert not out.exists()  # refused before anything was rolled out or written


@pytest.mark.slow
def test_eval_cli_double_matrix(eval_policy_dir, tmp_path, capsys, monkeypatch):
  """216 pairs x 1 start, 1 s, onsets in [0.1, 0.4] s: files, class sums by hand, and the physics
  of pairing (each faulty robot moves exactly like its start's healthy robot until the earlier onset,
  and differently after)."""
  seen = {}
  real = eval_pairs.run_double_matrix
  monkeypatch.setattr(eval_pairs, "run_double_matrix", lambda *a, **k: seen.setdefault("res", real(*a, **k)))
  out = str(tmp_path / "double")
  rc = load_eval_cli().main(["--policy", eval_policy_dir, "--double", "--episodes", "1", "--duration", "1",
                             "--onset", "0.1..0.4", "--out", out])
  stdout, err = capsys.readouterr()
  assert rc == 0, err
  with open(os.path.join(out, "double.json")) as f:
    m = json.load(f)
  assert len(m["pairs"]) == 216 and len(m["classes"]) == 12 and m["episodes"] == 1
  assert "FR_knee:free,RL_hip:locked" in m["pairs"]
  for name, c in m["classes"].items():
    rows = [r for r in m["pairs"].values() if r["pair_class"] == name]
    assert c["conditions"] == len(rows) and c["episodes"] == len(rows)
    assert c["success_rate"] == pytest.approx(np.mean([r["success_rate"] for r in rows]))
    assert c["worst_success_rate"] == min(r["success_rate"] for r in rows)
  assert m["success_rate"] == pytest.approx(np.mean([r["success_rate"] for r in m["pairs"].values()]))
  assert "diagonal" in stdout and "locked+locked" in stdout

  traj, on = seen["res"]["traj"], np.asarray(m["onsets_s"])[0]
  k0 = int(np.floor(on.min() / DT))  # samples 0..k0 lie at or before the earlier onset
  q = traj["qpos"]
  assert q.shape[0] == 217
  np.testing.assert_allclose(q[1:, : k0 + 1], np.broadcast_to(q[:1, : k0 + 1], q[1:, : k0 + 1].shape), atol=1e-6)
  after = np.abs(q[1:, -1] - q[:1, -1]).max(axis=-1)
  assert np.all(after > 1e-5), np.flatnonzero(after <= 1e-5)
