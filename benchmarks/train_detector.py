"""Trains the fault detector's classifier (mjx_quad/detect/net.py) on cached rollouts.

Data: `benchmarks/detector.py --seed S --cache FILE` npz files (native MuJoCo rollouts of
policies/random_faults). Never the test seed (2). Labels per joint and control sample k:
  * the failed joint from the first sample after the onset for `--label-steps` samples: its kind;
  * every joint of a healthy episode, every joint before the onset, the other joints after the
    onset (they are disturbed but healthy): healthy;  samples after a fall are left out.
Two rounds: the MLP is trained on all positives and a random share of the healthy samples, then
again with the healthy samples it scored highest added (the false-alarm tail). Thresholds: per
kind, `--margin` + the largest statistic the detector thresholds on the healthy walking of the
--calib files (`detect.calibrate`).

    # the shipped weights (data: benchmarks/detector.py --seed S --episodes E --healthy H --cache F)
    T="--train s1_e20_h400.npz s4_e80_h400.npz --calib s3_e20_h400.npz --hidden 128 64"
    python benchmarks/train_detector.py $T --steps 4000 --out w2.npz
    python benchmarks/train_detector.py $T --steps 8000 --out w3.npz
    python benchmarks/train_detector.py --train s1_e20_h400.npz s4_e80_h400.npz s6_e80_h200.npz \
        --calib s3_e20_h400.npz --hidden 128 64 --steps 6000 --seed 10 --out w4.npz
    python benchmarks/train_detector.py --train x --calib s3_e20_h400.npz s5_e20_h400.npz \
        --ensemble w2.npz w3.npz w4.npz                # -> mjx_quad/detector_weights.npz

Writes mjx_quad/detector_weights.npz (--out). Jax (CPU) for training only; inference is numpy.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mjx_quad.detect import detector as detect, features as F, net as detect_net  # noqa: E402


def load(path):
  with np.load(path, allow_pickle=False) as d:
    return {k: d[k] for k in d.files}


def episodes(data, meta, cfg, label_steps):
  """Yields (X [T, 12, N_INPUT], y [T, 12] with -1 = left out) per episode of one data file."""
  amap = detect.ActionMap(meta)
  dt = float(data["control_dt"])
  for g in ("fault", "healthy"):
    q, dq, a, fell = (data[f"{g}_{k}"] for k in ("joint_pos", "joint_vel", "action", "fell"))
    for b in range(q.shape[0]):
      st = F.step_features(amap, cfg, q[b, :-1], dq[b, :-1], amap.target(a[b]), q[b, 1:], dq[b, 1:])
      X = F.trajectory_windows(st.astype(np.float32))         # row t: sample k = t + 1
      T = X.shape[0]
      k = np.arange(1, T + 1)
      y = np.zeros((T, 12), np.int64)
      y[k < cfg.warmup_steps + 1] = -1
      fk = np.flatnonzero(fell[b])
      if fk.size:
        y[k >= fk[0]] = -1
      if g == "fault":
        k0 = int(np.floor(float(data["fault_onset"][b]) / dt + 1e-9)) + 1
        y[k >= k0 + label_steps] = -1
        post = (k >= k0) & (k < k0 + label_steps) & (y[:, 0] >= 0)
        y[post, int(data["fault_joint"][b])] = 1 + int(data["fault_kind"][b])
      yield g, b, X, y


def collect(files, meta, cfg, label_steps, neg_share, rng):
  xs, ys = [], []
  for path in files:
    for _, _, X, y in episodes(load(path), meta, cfg, label_steps):
      keep = (y > 0) | ((y == 0) & (rng.random(y.shape) < neg_share))
      xs.append(X[keep])
      ys.append(y[keep])
  return np.concatenate(xs), np.concatenate(ys)


def healthy_parts(data):
  """The healthy walking of a data file as trajectories: healthy episodes and fault episodes
  before their onset, each up to its first fall (what detect_eval counts as healthy time)."""
  dt = float(data["control_dt"])
  for g in ("fault", "healthy"):
    for b in range(data[f"{g}_joint_pos"].shape[0]):
      fi = np.flatnonzero(data[f"{g}_fell"][b])
      end = fi[0] if fi.size else data[f"{g}_fell"].shape[1] - 1  # last sample index
      if g == "fault":  # samples strictly before the onset
        end = min(end, int(np.ceil(float(data["fault_onset"][b]) / dt - 1e-9)) - 1)
      if end >= 1:
        yield {k: data[f"{g}_{k}"][b, :end + 1 - (k == "action")] for k in ("joint_pos", "joint_vel", "action")}


def train(X, y, hidden, steps, seed, lr=2e-3, batch=4096, pos_weight=20.0, init=None):
  import jax
  import jax.numpy as jnp
  import optax
  mean, std = X.mean(0), X.std(0) + 1e-3
  Xn = jnp.asarray((X - mean) / std)
  yj = jnp.asarray(y)
  wts = jnp.where(yj > 0, pos_weight, 1.0)
  sizes = [X.shape[1], *hidden, 3]
  key = jax.random.PRNGKey(seed)
  if init is None:
    params = []
    for i in range(len(sizes) - 1):
      key, k = jax.random.split(key)
      params.append((jax.random.normal(k, (sizes[i], sizes[i + 1])) * np.sqrt(2.0 / sizes[i]),
                     jnp.zeros(sizes[i + 1])))
  else:
    params = [(jnp.asarray(init[f"w{i}"]), jnp.asarray(init[f"b{i}"])) for i in range(len(sizes) - 1)]

  def fwd(p, x):
    for i, (w, b) in enumerate(p):
      x = x @ w + b
      if i < len(p) - 1:
        x = jax.nn.relu(x)
    return x

  def loss(p, idx):
    z = fwd(p, Xn[idx])
    ce = optax.softmax_cross_entropy_with_integer_labels(z, yj[idx])
    return (ce * wts[idx]).sum() / wts[idx].sum() + 1e-5 * sum((w ** 2).sum() for w, _ in p)

  opt = optax.adamw(optax.cosine_decay_schedule(lr, steps), weight_decay=1e-4)
  state = opt.init(params)

  @jax.jit
  def step(p, s, idx):
    lv, gr = jax.value_and_grad(loss)(p, idx)
    up, s = opt.update(gr, s, p)
    return optax.apply_updates(p, up), s, lv

  rng = np.random.default_rng(seed)
  t0 = time.time()
  for i in range(steps):
    params, state, lv = step(params, state, jnp.asarray(rng.integers(0, X.shape[0], batch)))
    if i % 500 == 0 or i == steps - 1:
      print(f"  step {i}: loss {float(lv):.4f} ({time.time() - t0:.0f} s)", flush=True)
  out = {"mean": mean.astype(np.float32), "std": std.astype(np.float32)}
  for i, (w, b) in enumerate(params):
    out[f"w{i}"], out[f"b{i}"] = np.asarray(w, np.float32), np.asarray(b, np.float32)
  return out


def scores(params, files, meta, cfg, label_steps):
  """Per file: list of (group, b, log-odds [T, 12, 2], y [T, 12])."""
  return [[(g, b, detect_net.log_odds(params, X), y) for g, b, X, y in episodes(load(p), meta, cfg, label_steps)]
          for p in files]


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--train", nargs="+", required=True)
  p.add_argument("--calib", nargs="*", default=[])
  p.add_argument("--policy", default="policies/random_faults")
  p.add_argument("--hidden", type=int, nargs="+", default=[64, 32])
  p.add_argument("--steps", type=int, default=4000)
  p.add_argument("--label-steps", type=int, default=12)
  p.add_argument("--neg-share", type=float, default=0.05)
  p.add_argument("--hard", type=int, default=200000, help="hardest healthy samples added in round 2")
  p.add_argument("--margin", type=float, default=0.5, help="added to the largest healthy log-odds")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--out", default=detect_net.WEIGHTS)
  p.add_argument("--recalibrate", action="store_true", help="no training: only the thresholds of --out")
  p.add_argument("--ensemble", nargs="+", default=None,
                 help="no training: --out = these weights files' MLPs (logits averaged), calibrated")
  a = p.parse_args(argv)
  with open(os.path.join(a.policy, "policy.json")) as f:
    meta = json.load(f)
  cfg = detect.DetectorConfig()
  if a.ensemble:
    params = detect_net.ensemble([m for w in a.ensemble for m in detect_net.members(detect_net.load(w))], [0, 0])
  elif a.recalibrate:
    params = detect_net.load(a.out)
  else:
    params = fit(a, meta, cfg)
  params = dict(params, threshold=np.zeros(2, np.float32))
  detect_net.save(a.out, params)
  healthy = [tr for path in (a.calib or a.train) for tr in healthy_parts(load(path))]
  cfg = detect.calibrate(healthy, meta, dataclasses.replace(cfg, weights=a.out), margin=a.margin)
  params["threshold"] = np.asarray(cfg.threshold, np.float32)
  print(f"thresholds (free, locked) on {len(healthy)} healthy records: {params['threshold']}")
  detect_net.save(a.out, params)
  print(f"wrote {a.out}")
  return 0


def fit(a, meta, cfg):
  """Round 1 (positives + a random share of healthy samples), round 2 (+ the hardest healthy)."""
  rng = np.random.default_rng(a.seed)
  X, y = collect(a.train, meta, cfg, a.label_steps, a.neg_share, rng)
  print(f"round 1: {len(y)} samples ({(y == 1).sum()} free, {(y == 2).sum()} locked)", flush=True)
  params = train(X, y, a.hidden, a.steps, a.seed)
  if a.hard:
    hx = []
    for path in a.train:
      for _, _, Xe, ye in episodes(load(path), meta, cfg, a.label_steps):
        s = detect_net.log_odds(params, Xe).max(-1)
        m = (ye == 0) & (s > -4.0)
        hx.append((s[m], Xe[m]))
    s = np.concatenate([h[0] for h in hx])
    xh = np.concatenate([h[1] for h in hx])
    top = np.argsort(-s)[:a.hard]
    X, y = np.concatenate([X, xh[top]]), np.concatenate([y, np.zeros(len(top), np.int64)])
    print(f"round 2: + {len(top)} hard healthy samples (log-odds >= {s[top].min():.2f})", flush=True)
    params = train(X, y, a.hidden, a.steps, a.seed + 1)
  return params


if __name__ == "__main__":
  sys.exit(main())
