"""Every policy shipped under policies/ works as its README says, from its files alone.

Per policy directory (one with a policy.json):
* it loads (numpy loader and the eval loader, which checks the SHA-256 of every robot file it
  was trained on against the files in this checkout: a changed models/ file fails here);
* actor.onnx computes the same function as actor.npz (onnxruntime, 5e-5) on random observations
  of the documented size, and the actions are finite and inside [-1, 1];
* a policy that ships its own fault detector (detector_weights.npz) has one `detect` can read;
* healthy, in native MuJoCo (CPU, float64: not the simulator it was trained in), two robots from
  the policy's noisy start poses walk for 3 s without falling, forward at >= 0.1 m/s (the target
  is 0.2 m/s; the shipped READMEs measure 0.19-0.22) and without turning away (|y| < 0.15 m).
The thresholds are loose on purpose: they catch a broken export or a changed robot, not a
slightly worse gait (the READMEs' evals measure that).
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from mjx_quad.detect import detector as detect
from mjx_quad import evaluate as ev
from mjx_quad.deploy import export

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
POLICIES = os.path.join(ROOT, "policies")
SHIPPED = sorted(d for d in os.listdir(POLICIES) if os.path.isfile(os.path.join(POLICIES, d, "policy.json")))


def test_the_shipped_policies_are_found():
  assert {"fr_knee_free", "random_faults", "random_faults_flags", "random_faults_no_flags",
          "go2_fr_knee_free", "onboard_fr_knee_free"} <= set(SHIPPED), SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_policy_files_agree(name):
  path = os.path.join(POLICIES, name)
  assert os.path.isfile(os.path.join(path, "README.md"))
  lp = ev.check_robot(ev.load(path))  # raises on robot files changed since export
  pol = export.load_policy(path)
  obs = np.random.default_rng(0).normal(size=(16, pol.obs_size)).astype(np.float32) * 2.0
  act = pol(obs)
  assert act.shape == (16, 12) and np.isfinite(act).all() and np.abs(act).max() <= 1.0
  ort = pytest.importorskip("onnxruntime")
  sess = ort.InferenceSession(os.path.join(path, "actor.onnx"), providers=["CPUExecutionProvider"])
  (onnx_act,) = sess.run(None, {sess.get_inputs()[0].name: obs})
  # float32 both ways, summed in different orders (onnxruntime's kernels differ by CPU): 1.2e-5
  # seen on an AMD EPYC where the actor is steep; a broken export is off by 1e-2 or more
  np.testing.assert_allclose(onnx_act, act, atol=5e-5)
  weights = os.path.join(path, detect.POLICY_WEIGHTS)
  if os.path.exists(weights):
    assert detect.weights_for(path) == weights
    det = detect.Detector(lp.meta, detect.DetectorConfig(weights=weights))
    assert np.isfinite(det.threshold).all() and det.threshold.shape == (2,)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_policy_walks_healthy_in_native_mujoco(name):
  lp = ev.load(os.path.join(POLICIES, name))
  steps = int(round(3.0 / lp.control_dt))
  fault = ev.resolve_fault("none", 2, 0, lp.env_config)
  traj = ev.rollout(lp, ev.start_keys(3, 2), fault, steps, backend="mujoco")
  assert not np.asarray(traj["fell"]).any(), f"{name} fell healthy"
  com = np.asarray(traj["com"])                       # [B, T + 1, 3]
  speed = (com[:, -1, 0] - com[:, 0, 0]) / (steps * lp.control_dt)
  assert (speed >= 0.1).all(), f"{name}: forward speed {speed} m/s"
  assert (np.abs(com[:, -1, 1] - com[:, 0, 1]) < 0.15).all(), f"{name}: lateral {com[:, -1, 1] - com[:, 0, 1]}"
