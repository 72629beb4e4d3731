"""The ONNX graph against the numpy policy and a by-hand reference, far outside the training
distribution (+-50 sigma, a zero-variance input), for a fresh export and every shipped policy."""
from __future__ import annotations

import glob
import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.deploy import export
from mjx_quad.agent import normalizer

ort = pytest.importorskip("onnxruntime")
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(REPO, "policies", "*", "actor.onnx")))


def by_hand(meta, arrays, obs):
  """policy.json's formulas in float64: clip((obs - mean) / std, -clip, clip), then the MLP."""
  x = obs.astype(np.float64)
  norm = meta["observation"]["normalizer"]
  if norm:
    x = np.clip((x - np.asarray(norm["mean"])) / np.asarray(norm["std"]), -norm["clip"], norm["clip"])
  acts = {"relu": lambda v: np.maximum(v, 0.0), "tanh": np.tanh, "linear": lambda v: v}
  for spec in meta["network"]["layers"]:
    x = acts[spec["activation"]](x @ arrays[spec["kernel"]].astype(np.float64) + arrays[spec["bias"]])
  return x


def far_obs(mean, std, seed):
  """Rows at 0, +-1, +-5 and +-50 sigma (random signs per entry)."""
  rng = np.random.default_rng(seed)
  rows = [mean]
  for k in (1.0, 5.0, 50.0):
    for _ in range(3):
      rows.append(mean + k * std * rng.choice([-1.0, 1.0], size=mean.shape))
  return np.asarray(rows, np.float32)


def _onnx(path, obs):
  sess = ort.InferenceSession(os.path.join(path, "actor.onnx"), providers=["CPUExecutionProvider"])
  return sess.run(["action"], {"obs": obs})[0]


def _check(path, obs):
  meta = json.load(open(os.path.join(path, "policy.json")))
  with np.load(os.path.join(path, "actor.npz"), allow_pickle=False) as z:
    arrays = {k: z[k] for k in z.files}
  want = by_hand(meta, arrays, obs)
  pol = export.load_policy(path)
  np.testing.assert_allclose(pol(obs), want, atol=1e-5)
  np.testing.assert_allclose(_onnx(path, obs), want, atol=1e-5)
  return want


@pytest.mark.skipif(not SHIPPED, reason="no shipped policies")
@pytest.mark.parametrize("path", SHIPPED, ids=[os.path.basename(p) for p in SHIPPED])
def test_shipped_onnx_equals_numpy_policy(path):
  meta = json.load(open(os.path.join(path, "policy.json")))
  norm = meta["observation"]["normalizer"]
  assert norm is not None
  obs = far_obs(np.asarray(norm["mean"]), np.asarray(norm["std"]), seed=0)
  want = _check(path, obs)
  # the +-50 sigma rows are clipped at +-10: the clip is what makes them agree, and they differ
  # from the policy's output without a clip
  unclipped = dict(meta)
  unclipped["observation"] = dict(meta["observation"], normalizer=dict(norm, clip=1e9))
  with np.load(os.path.join(path, "actor.npz"), allow_pickle=False) as z:
    raw = by_hand(unclipped, {k: z[k] for k in z.files}, obs)
  assert np.abs(raw[-3:] - want[-3:]).max() > 1e-3


def test_fresh_export_with_a_zero_variance_input(env_none, tmp_path):
  rng = np.random.default_rng(1)
  d = env_none.observation_size
  sizes = [d, 16, 16, 12]
  params = {"params": {f"Dense_{i}": {"kernel": rng.normal(0, 1 / np.sqrt(a), (a, b)).astype(np.float32),
                                      "bias": rng.normal(0, 0.1, b).astype(np.float32)}
                       for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:]))}}
  data = rng.normal(0.5, 2.0, (256, d)).astype(np.float32)
  data[:, 5] = 0.25  # a constant input (like a fault flag never seen set): variance exactly 0
  stats = normalizer.update(normalizer.init(d), jnp.asarray(data))
  stats = stats.replace(var=stats.var.at[5].set(0.0))
  path = str(tmp_path / "pol")
  export.save_policy(path, params, env=env_none, obs_stats=stats)
  mean = np.asarray(stats.mean, np.float64)
  std = np.sqrt(np.asarray(stats.var, np.float64) + 1e-8)
  obs = far_obs(mean, std, seed=2)
  obs[:, 5] = 0.25 + np.array([0.0] + [0.3, -0.3] * 4 + [1.0] * (len(obs) - 9))[:len(obs)]  # 3000 sigma
  want = _check(path, obs)
  # the JAX normaliser (what training feeds the actor) gives the same normalised input
  z = np.asarray(normalizer.normalize(stats, jnp.asarray(obs)))
  meta = json.load(open(os.path.join(path, "policy.json")))
  n = meta["observation"]["normalizer"]
  np.testing.assert_allclose(np.clip((obs - np.asarray(n["mean"])) / np.asarray(n["std"]), -10, 10), z, atol=1e-5)
  assert np.abs(z[1:, 5]).max() == 10.0
  assert np.all(np.isfinite(want))
