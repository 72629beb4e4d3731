"""Nothing lost on resume and on failed writes: --resume takes the newest checkpoint that restores
(each one passed over said in one line and kept intact), --from-checkpoint STEP picks one, pruning
never removes the newest readable checkpoint, and a checkpoint or policy write that fails part-way
is one line naming the path while the previous checkpoint and policy load unchanged; and a run
whose learner keeps diverging stops (the divergence guard's runner end, here because it shares this
file's compiled iteration; the guard itself: tests/test_divergence.py)."""
from __future__ import annotations

import errno
import json
import os

import jax
import numpy as np
import orbax.checkpoint as ocp
import pytest

from mjx_quad.agent import normalizer, td3
from mjx_quad.config import EnvConfig, TD3Config, TrainConfig
from mjx_quad.deploy import export
from mjx_quad.train import checkpoint, run_dir, runner, trainer as training

TINY = dict(num_envs=4, env_steps_per_iter=2, updates_per_iter=2, batch_size=16, buffer_size=64,
            warmup_steps=8, eval_episodes=1, stop_on="none", log_every_s=0.0, checkpoint_every_s=0.0,
            eval_every_s=1e9, keep_checkpoints=2)
ENV = EnvConfig(fault="FR_knee:free@0.1", episode_steps=6)
STEPS_PER_ITER = 4 * 2


def _files(path):
  out = {}
  for d, _, fs in os.walk(path):
    for f in fs:
      with open(os.path.join(d, f), "rb") as fh:
        out[os.path.relpath(os.path.join(d, f), path)] = fh.read()
  return out


def _fail_json_writes(monkeypatch, times=None):
  """Makes orbax's JSON writes (the checkpoint's meta, written beside its arrays) fail with 'No
  space left on device': a checkpoint write that fails part-way. `times`: only the first n."""
  real = ocp.JsonCheckpointHandler._save_fn
  calls = []

  def fail(self, *a, **k):
    calls.append(1)
    if times is None or len(calls) <= times:
      raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return real(self, *a, **k)
  monkeypatch.setattr(ocp.JsonCheckpointHandler, "_save_fn", fail)
  return calls


def _tree(seed):
  r = np.random.default_rng(seed)
  return {"w": r.normal(size=(3, 4)).astype(np.float32), "n": np.array(seed, np.int32)}


def test_a_checkpoint_write_that_fails_part_way_leaves_the_previous_one_intact(tmp_path, monkeypatch):
  ck = str(tmp_path / "checkpoints")
  checkpoint.save(ck, 1, _tree(1), {"iteration": 1})
  before = _files(ck)
  _fail_json_writes(monkeypatch)
  with pytest.raises(checkpoint.CheckpointWriteError) as e:
    checkpoint.save(ck, 2, _tree(2), {"iteration": 2})
  msg = str(e.value)
  assert "\n" not in msg and repr(os.path.join(ck, "2")) in msg and "No space left on device" in msg, msg
  monkeypatch.undo()
  assert checkpoint.steps(ck) == [1] and _files(ck) == before  # no partial directory left beside it
  tree, meta, step = checkpoint.restore(ck, _tree(0))
  assert step == 1 and meta["iteration"] == 1
  np.testing.assert_array_equal(tree["w"], _tree(1)["w"])
  with pytest.raises(checkpoint.CheckpointError, match="already exists: kept, not overwritten"):
    checkpoint.save(ck, 1, _tree(5), {})
  np.testing.assert_array_equal(checkpoint.restore(ck, _tree(0))[0]["w"], _tree(1)["w"])


def test_pruning_never_removes_the_newest_readable_checkpoint(tmp_path, monkeypatch):
  ck = str(tmp_path / "checkpoints")
  for s in (1, 2, 3):
    checkpoint.save(ck, s, _tree(s), {"iteration": s})
  # checkpoint 4 is written but does not read back: keep=1 keeps it (newest) AND 2 (readable)
  real = checkpoint.verify

  def flip_on_4(d, step, tree):  # the disk gives back other bytes than were written for 4
    return real(d, step, dict(tree, w=tree["w"] + 1) if step == 4 else tree)
  monkeypatch.setattr(checkpoint, "verify", flip_on_4)
  with pytest.raises(checkpoint.CheckpointWriteError, match="reads back other values"):
    run_dir.save_checkpoint(ck, 4, _tree(4), {"iteration": 4}, keep=1, readable=2)
  assert checkpoint.steps(ck) == [4, 2]
  monkeypatch.undo()
  # a checkpoint that reads back is the newest readable one: the others go (keep=1)
  path, readable = run_dir.save_checkpoint(ck, 5, _tree(5), {"iteration": 5}, keep=1, readable=2)
  assert readable == 5 and checkpoint.steps(ck) == [5] and path == os.path.join(ck, "5")
  # the direct rule: the protected step survives any keep
  for s in (6, 7):
    checkpoint.save(ck, s, _tree(s), {})
  assert checkpoint.prune(ck, 1, protect=5) == [6] and checkpoint.steps(ck) == [7, 5]


@pytest.fixture(scope="module")
def export_parts():
  """A trainer (no compile) and two policy snapshots of it, by hand."""
  tr = training.Trainer(ENV, TD3Config(), TrainConfig(**{k: v for k, v in TINY.items()}))
  snaps = []
  for seed in (1, 2):
    agent = td3.init(jax.random.PRNGKey(seed), tr.obs_size, tr.action_size, tr.nets, tr.td3_config)
    snaps.append(jax.device_get({"actor_params": td3.policy_params(agent),
                                 "obs_stats": normalizer.init(tr.obs_size), "hp": tr.hp}))
  return tr, snaps


def _layers(path):
  return [(k.copy(), b.copy()) for k, b in export.load_policy(path).layers]


@pytest.mark.parametrize("where", ["policy.json", "final rename"])
def test_a_policy_export_that_fails_part_way_leaves_the_previous_policy(tmp_path, monkeypatch, export_parts, where):
  tr, snaps = export_parts
  pol = str(tmp_path / "policy")
  run_dir.export_learner(pol, tr, snaps[0], 0, {})
  before = _layers(pol)
  if where == "policy.json":  # after actor.npz was written into the temporary directory
    def fail(*a, **k):
      raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(export.json, "dump", fail)
  else:  # the old policy already moved to policy.old, the new one cannot be moved in
    real = os.rename

    def fail(src, dst):
      if os.path.basename(src).startswith(".tmp-policy") and dst == pol:
        raise OSError(errno.EACCES, os.strerror(errno.EACCES))
      return real(src, dst)
    monkeypatch.setattr(export.os, "rename", fail)
  with pytest.raises(checkpoint.CheckpointWriteError) as e:
    run_dir.export_learner(pol, tr, snaps[1], 0, {})
  monkeypatch.undo()
  msg = str(e.value)
  assert "\n" not in msg and repr(os.path.abspath(pol)) in msg and "previous one is kept" in msg, msg
  after = _layers(pol)
  assert all(np.array_equal(a, b) for la, lb in zip(before, after) for a, b in zip(la, lb))
  assert sorted(os.listdir(tmp_path)) == ["policy"]  # no temporary or .old directory left
  # and a later export goes through
  run_dir.export_learner(pol, tr, snaps[1], 0, {})
  assert not np.array_equal(_layers(pol)[0][0], before[0][0])


def test_recover_policy_puts_back_an_export_cut_off_between_its_renames(tmp_path):
  pol = tmp_path / "policy"
  (tmp_path / "policy.old").mkdir()
  (tmp_path / "policy.old" / "policy.json").write_text("{}")
  (tmp_path / ".tmp-policyab12").mkdir()  # an export's temporary directory, cut off by a crash
  (tmp_path / "policy_notes").mkdir()
  assert "restored the previous policy" in run_dir.recover_policy(str(pol))
  assert (pol / "policy.json").read_text() == "{}" and not (tmp_path / "policy.old").exists()
  assert sorted(os.listdir(tmp_path)) == ["policy", "policy_notes"]
  assert run_dir.recover_policy(str(pol)) is None  # nothing to do


@pytest.mark.slow
def test_resume_goes_past_a_corrupt_checkpoint_and_from_a_chosen_one(tmp_path, capfd, monkeypatch):
  out = str(tmp_path / "run")
  ck = os.path.join(out, "checkpoints")
  aside = os.path.join(out, run_dir.SKIPPED_SUBDIR)
  # 5 iterations, a checkpoint after each, the newest 2 kept
  runner.run(ENV, TD3Config(), TrainConfig(**TINY, total_steps=5 * STEPS_PER_ITER), out)
  assert checkpoint.steps(ck) == [5, 4]
  meta_file = next(os.path.join(d, f) for d, _, fs in os.walk(os.path.join(ck, "5", "meta")) for f in fs)
  with open(meta_file, "wb") as f:
    f.write(b"\x00 not json")
  bad = _files(os.path.join(ck, "5"))
  capfd.readouterr()

  s = runner.run(ENV, TD3Config(), TrainConfig(**TINY, total_steps=7 * STEPS_PER_ITER), out, resume=True)
  o, err = capfd.readouterr()
  skipped = [l for l in err.splitlines() if "skipped checkpoint" in l]
  assert len(skipped) == 1 and os.path.join(ck, "5") in skipped[0] and "corrupt" in skipped[0], err
  assert f"resumed from {ck}/4 (iteration 4" in o
  assert _files(os.path.join(aside, "5")) == bad  # kept, byte for byte, out of the resume's way
  assert s["iterations"] == 7 and checkpoint.steps(ck) == [7, 6]

  # --from-checkpoint 6: 7 is set aside (intact), the run goes on from 6; its first checkpoint
  # write fails part-way: one error line, the newest readable checkpoint (6) stays, training goes on
  seven = _files(os.path.join(ck, "7"))
  _fail_json_writes(monkeypatch, times=1)
  s = runner.run(ENV, TD3Config(), TrainConfig(**TINY, total_steps=9 * STEPS_PER_ITER), out, resume=True,
                 from_checkpoint=6)
  monkeypatch.undo()
  o, err = capfd.readouterr()
  assert f"resumed from {ck}/6 (iteration 6" in o
  assert _files(os.path.join(aside, "7")) == seven
  failed = [l for l in err.splitlines() if l.startswith("error: checkpoint not written to")]
  assert len(failed) == 1 and repr(os.path.join(ck, "7")) in failed[0] and os.path.join(ck, "6") in failed[0], err
  assert s["iterations"] == 9 and checkpoint.steps(ck) == [9, 8]
  tr = s["trainer"]
  tree, meta, step = checkpoint.restore(ck, tr.checkpoint_tree(s["state"]))
  assert step == 9 and int(tree["counters"]["iteration"]) == 9
  assert export.load_policy(os.path.join(out, "policy")).meta["checkpoint"]["iteration"] == 9
  lines = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl"))]
  # each process logged every iteration it ran: 1-5, then 5-7 from 4, then 7-9 from 6
  assert [r["iteration"] for r in lines if "iteration" in r] == [1, 2, 3, 4, 5, 5, 6, 7, 7, 8, 9]


@pytest.mark.slow
def test_a_learner_that_keeps_diverging_stops_the_run(tmp_path, capfd):
  """A critic learning rate of 1e30 overflows the critic from its second update on: every
  iteration goes back to the last finite state, and after max_restores = 2 in a row the run
  stops, saying so, with that finite state saved."""
  out = str(tmp_path / "run")
  tc = TrainConfig(**TINY, max_restores=2, total_steps=400)  # the resume test's iteration: from the cache
  s = runner.run(ENV, TD3Config(critic_lr=1e30), tc, out)
  err = capfd.readouterr().err
  assert s["stop_reason"].startswith("diverged: 2 restores in a row"), s["stop_reason"]
  assert "the learner went back to its last finite state" in err and "stopped: diverged" in err
  recs = [json.loads(l) for l in open(os.path.join(out, "metrics.jsonl"))]
  assert recs[-1]["guard/worst_streak"] >= 2 and recs[-1]["guard/restores"] >= 2
  assert s["env_steps"] < 400  # stopped before the budget
  agent = jax.device_get(s["state"].agent)
  assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(agent) if np.issubdtype(x.dtype, np.floating))
