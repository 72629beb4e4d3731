#!/usr/bin/env python
"""Evaluate an exported policy (policy.json + actor.npz) on joint-fault scenarios.

  python eval.py --policy policies/fr_knee_free --scenario seed-sim --out out/seed-sim
  python eval.py --policy DIR --scenario seed-onset --out out/seed-onset --video
  python eval.py --policy DIR --fault RL_hip:locked@1.5 --episodes 32 --init-noise 0.05 --out out/rl
  python eval.py --policy DIR --matrix --episodes 32 --out out/matrix
  python eval.py --policy DIR --double --onset 0..5 --out out/double              # two legs' joints fail
  python eval.py --policy DIR --detect --out out/detect                             # the fault detector
  python eval.py --policy DIR --scenario seed-sim --backend mujoco --out out/native   # sim-to-sim
  python eval.py --policy DIR --robustness --out out/robustness                     # native, 4 starts per cell
  python eval.py --policy DIR --robustness latency_25ms,motor_x0.6 --backend mjx --out out/rob-mjx

A scenario run rolls the faulty robot AND the healthy robot (same policy, fault 'none') out from
the same starts for the whole duration (default: the policy's episode, 10 s; no auto-reset, metrics
stop at a fall) and writes EVALDIR/metrics.json, trajectory.npz and PNG plots (COM path vs healthy,
COM deviation, roll/pitch/heading, the 12 joint velocities with the failed joint marked).
Scenarios: seed-sim = FR_knee:free (from t = 0); seed-onset = FR_knee:free@0.2; healthy = none.
Without --scenario/--fault/--matrix/--double/--detect the policy's own training fault is used if it is a fixed one,
else seed-sim.

--matrix runs healthy + every single-joint fault (12 joints x free/locked) over --episodes random
starts each, all in one batched MJX rollout, and writes EVALDIR/matrix.json and matrix.png.
--double runs healthy + every pair of joints on two different legs x free/locked each (216 double
faults, mjx_quad/evaluate/pairs.py) over --episodes starts (default 4), all in one batch on --backend
(mjx, or mujoco: native MuJoCo, the same double.json), and writes EVALDIR/double.json: success per
pair and per pair class (front / rear / side / diagonal legs x the two kinds).

--robustness [VARIANTS] runs the robustness suite (mjx_quad/evaluate/robustness.py, docs/robustness.md):
each named perturbation (latency, motor strength, friction, mass, pushes, sensor noise, rough floor,
accurate solver; default all) x healthy + the 24 single faults (with --fault JOINT:KIND[,...]: those
alone, e.g. a specialist's own) at onset 0 s and at a mid-gait onset
(uniform in --onset, default 1..5 s, per start) over --episodes starts (default 4), on --backend
(default mujoco: native, CPU, float64; mjx skips the native-only variants); writes
EVALDIR/robustness.json, robustness.txt and robustness.png (no-fall rate per variant x case).

--detect measures the fault detector (mjx_quad/detect/detector.py, docs/detector.md) on rollouts: every
single-joint fault x --episodes (default 4) with its onset drawn uniformly in --onset (default
0.5..5 s), plus --healthy-episodes healthy robots (default 32), each --duration long, in one batch
on --backend; writes EVALDIR/detect.json (accuracy overall, per kind and per condition, delay after
the onset, false alarms per healthy robot-hour; mjx_quad/detect/measure.py defines them). --matrix,
--double and --detect combine with each other and with a scenario run; each writes its own files.

COM = subtree_com of the torso body (the whole robot's centre of mass). Bad input (a missing or
corrupt policy directory, an unknown scenario, a malformed fault spec) gives one line
'error: ...' on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import os
import sys
import time


class _Parser(argparse.ArgumentParser):
  def error(self, message):  # one line, exit 2 (argparse prints the usage too)
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
  p = _Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--policy", required=True, metavar="DIR", help="exported policy directory")
  p.add_argument("--scenario", default=None, help="seed-sim | seed-onset | healthy")
  p.add_argument("--fault", default=None, metavar="SPEC",
                 help="fault spec (grammar of mjx_quad/sim/faults.py: FR_knee:free, FR_knee:free@0.2, "
                      "RL_hip:locked=0.6@1.5, 'random', ...); a distribution is sampled per episode")
  p.add_argument("--matrix", action="store_true", help="the fault-tolerance matrix (25 scenarios)")
  p.add_argument("--double", action="store_true",
                 help="the double-fault matrix: 216 pairs of joints on different legs, success per pair class "
                      "(either --backend)")
  p.add_argument("--detect", action="store_true",
                 help="measure the fault detector on every single-joint fault + healthy robots (detect.json)")
  p.add_argument("--robustness", nargs="?", const="all", default=None, metavar="VARIANTS",
                 help="the robustness suite (robustness.json, .txt, .png; docs/robustness.md): named "
                      "perturbations (comma-separated, or FIELD=V[..HI][+...] over DRConfig's fields, floor, "
                      "solver, push_window_s) x healthy + 24 single faults at onset 0 and at --onset (1..5 s) "
                      "[VARIANTS default: all]")
  p.add_argument("--commands", default=None, metavar="SCHEDULE",
                 help="a command policy plays a velocity-command schedule 'vx,vy,yaw@t; ...' (or 'standard': "
                      "forward, stop, turn left, sideways, backward, turn right, 4 s each), healthy and under "
                      "each single fault (or those of --fault) at onset 0 and at --onset [2..20]: RMS tracking "
                      "error per segment, falls, plot (mjx_quad/evaluate/command_eval.py); --backend mujoco default. "
                      "With --matrix, --double or --robustness: their robots follow the schedule instead of "
                      "walking straight ahead (--duration default: its last start + 4 s)")
  p.add_argument("--detector-weights", default=None, metavar="NPZ",
                 help="the --detect classifier [default: POLICY/detector_weights.npz if the policy ships "
                      "one, else the package's (trained on policies/random_faults' gait)]")
  p.add_argument("--out", default=None, metavar="EVALDIR", help="output directory [default: out/eval-<name>]")
  p.add_argument("--episodes", type=int, default=None,
                 help="starts per scenario, each a different start pose [default: 32 for --matrix and a "
                      "scenario; 4 per fault condition for --detect and --double, per cell for --robustness; "
                      "1 for a scenario with --init-noise 0 (one deterministic start)]")
  p.add_argument("--healthy-episodes", type=int, default=None, metavar="N",
                 help="healthy robots of --detect (false alarms) [default: 32]")
  p.add_argument("--seed", type=int, default=0, help="seed of the start poses [default: 0]")
  p.add_argument("--backend", default=None,
                 help="mjx (batched, jitted) | mujoco (native, CPU, float64) [default: mjx; mujoco for --robustness]")
  p.add_argument("--duration", type=float, default=None, metavar="S",
                 help="episode length in s [default: the policy's episode, 10 s]")
  p.add_argument("--init-noise", type=float, default=None, metavar="RAD",
                 help="joint-angle noise of the start pose [default: the policy's training init_noise "
                      "(policy.json env_config), so N episodes are N different starts; faulty and healthy "
                      "robots share each start; 0: the exact home pose]")
  p.add_argument("--onset", default=None, metavar="S|LO..HI",
                 help="fault onset of the --matrix, --double and --detect faults, s; LO..HI draws each start's "
                      "onset uniformly (--matrix: the same onset for every condition of that start; --double: "
                      "two per start, one per joint; --detect: one per episode; --robustness: the mid-gait "
                      "onset, one per start) [0; 0.5..5 for --detect; 1..5 for --robustness]")
  p.add_argument("--video", action="store_true",
                 help="render the faulty robot of episode 0 (mp4 or gif) off-screen; needs a GL context "
                      "(MUJOCO_GL=egl)")
  p.add_argument("--robot", default=None, metavar="SPEC",
                 help="robot spec to evaluate on [default: the policy's own, from policy.json]; a policy "
                      "is refused (one-line error) on a different robot or on robot files changed since export")
  p.add_argument("--compile-cache", default=None, metavar="DIR|none",
                 help="persistent XLA compilation cache, as train.py's (a later eval loads its compiled "
                 "rollout) [$JAX_COMPILATION_CACHE_DIR if set, else ~/.cache/mjx_quad/jax]")
  p.add_argument("--quiet", action="store_true", help="no table")
  return p


def _err(msg: str) -> int:
  print(f"error: {msg}", file=sys.stderr)
  return 2


def pick_gl(environ=os.environ, find_library=None):
  """--video without a display: MUJOCO_GL=egl, else osmesa, where the library exists and the user
  has not chosen (MUJOCO_GL, DISPLAY, WAYLAND_DISPLAY unset); it must be set before mujoco is
  imported, so only while it is not. Returns the platform set, or None."""
  import ctypes.util
  find_library = find_library or ctypes.util.find_library
  if "mujoco" in sys.modules or any(environ.get(k) for k in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")):
    return None
  for gl, lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
    if find_library(lib):
      environ["MUJOCO_GL"] = gl
      environ.setdefault("PYOPENGL_PLATFORM", gl)
      return gl
  return None


def main(argv=None) -> int:
  """eval.py, holding its --out directory's lock (mjx_quad.train.run_lock) until it returns."""
  from mjx_quad.train import run_lock
  return run_lock.run_holding(_main, argv)


def _main(argv, held) -> int:
  args = build_parser().parse_args(argv)
  from mjx_quad.train import run_lock
  # one eval per --out directory (OUT/.lock), taken before jax is imported so that a second one
  # is refused at once; a run's eval/ has its own lock, not the training one
  if args.out:
    try:
      held.append(run_lock.acquire(args.out, "eval", say=lambda m: print(m, file=sys.stderr)) and args.out)
    except (run_lock.RunLocked, OSError) as e:
      return _err(str(e))
  if args.video:
    pick_gl()
  from mjx_quad import evaluate as ev
  from mjx_quad.train import compile_cache
  from mjx_quad.sim import faults
  from mjx_quad.evaluate import plots, video
  say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
  try:
    compile_cache.enable(args.compile_cache, say=lambda m: print(m, file=sys.stderr))
  except ValueError as e:
    return _err(str(e))

  # ----- validate everything cheap before any compilation ----------------------------------
  if args.scenario is not None and args.fault is not None:
    return _err("give --scenario or --fault, not both")
  if args.scenario is not None and args.scenario not in ev.SCENARIOS:
    return _err(f"unknown scenario {args.scenario!r}; expected one of {', '.join(ev.SCENARIOS)}")
  suite_backend = args.backend or "mujoco"  # the robustness suite and --commands: native by default
  args.backend = args.backend or "mjx"
  if args.backend not in ("mjx", "mujoco"):
    return _err(f"unknown backend {args.backend!r}; expected 'mjx' or 'mujoco'")
  if args.episodes is not None and args.episodes < 1:
    return _err(f"--episodes must be >= 1, got {args.episodes}")
  if args.healthy_episodes is not None and args.healthy_episodes < 1:
    return _err(f"--healthy-episodes must be >= 1, got {args.healthy_episodes}")
  if args.seed < 0:
    return _err(f"--seed must be >= 0, got {args.seed}")
  if args.init_noise is not None and not args.init_noise >= 0:
    return _err(f"--init-noise must be >= 0, got {args.init_noise}")
  from mjx_quad.train.flags import parse_range
  try:  # 'S' or 'LO..HI' ('LO,HI' still parses, with a deprecation note)
    r = parse_range(args.onset or "0", allow_single=True)
    parts = [r] if isinstance(r, float) else list(r)
  except ValueError:
    parts = []
  if len(parts) not in (1, 2) or not all(0 <= x < float("inf") for x in parts) or parts[0] > parts[-1]:
    return _err(f"--onset must be a time >= 0 or a range LO..HI with 0 <= LO <= HI, got {args.onset!r}")
  onset = parts[0] if len(parts) == 1 else (parts[0], parts[1])
  try:
    rob_only = None
    if args.fault is not None and args.robustness is not None:  # the suite's cases: healthy + these
      from mjx_quad.evaluate import robustness
      rob_only = [c.strip() for c in args.fault.split(",")]
      robustness.case_specs(0.0, rob_only)
    elif args.fault is not None and args.commands is None:
      faults.parse_spec(args.fault)
    lp = ev.check_robot(ev.load(args.policy), args.robot)
    under_schedule = args.commands is not None and (args.matrix or args.double or args.robustness is not None)
    if args.commands is not None:
      from mjx_quad.evaluate import command_eval
      if args.detect or args.scenario is not None:
        raise ev.EvalError("--commands plays its schedule alone or under --matrix, --double or --robustness: "
                           "not with --scenario or --detect")
      schedule, cmd_notes = command_eval.parse_schedule(args.commands, lp.env_config.commands)
      for note in cmd_notes:
        print(f"warning: {note}", file=sys.stderr)
      cmd_only = None if args.fault is None else [c.strip() for c in args.fault.split(",")]
      cmd_onset = command_eval.DEFAULT_ONSET_S if args.onset is None else onset
      if under_schedule:  # the suites' robots follow the schedule instead of walking straight ahead
        lp = command_eval.with_schedule(lp, schedule)
        args.duration = schedule[-1][0] + command_eval.SEGMENT_S if args.duration is None else args.duration
    sched_meta = {"command_schedule": [list(seg) for seg in schedule]} if under_schedule else {}
    steps = ev.steps_for(lp, args.duration)
    if under_schedule and schedule[-1][0] >= steps * lp.control_dt:
      raise ev.EvalError(f"--commands' last segment starts at {schedule[-1][0]:g} s, after the "
                         f"{steps * lp.control_dt:g} s run; give a longer --duration")
    if args.matrix or args.double:
      ev.check_onset(onset, steps * lp.control_dt, f"--onset {args.onset} s of --matrix/--double",
                     "; give an earlier --onset or a longer --duration")
    if args.detector_weights and not args.detect:
      raise ev.EvalError(f"--detector-weights {args.detector_weights} needs --detect")
    if args.robustness is not None:
      from mjx_quad.evaluate import robustness
      variants = robustness.parse_variants(args.robustness)
      rob_onset = robustness.DEFAULT_MID_ONSET_S if args.onset is None else onset
      ev.check_onset(rob_onset, steps * lp.control_dt, f"the mid-gait onset {args.onset or '1..5'} s of --robustness",
                     "; give an earlier --onset or a longer --duration")
    if args.detect:
      from mjx_quad.detect import detector as detect, measure as detect_eval
      det_config = detect.DetectorConfig(weights=args.detector_weights or detect.weights_for(lp.path))
      detect.Detector(lp.meta, det_config)  # a policy it cannot read (not PD control) or bad weights fail here
      det_onset = detect_eval.DEFAULT_ONSET_S if args.onset is None else (parts[0], parts[-1])
      if det_onset[1] >= steps * lp.control_dt:
        raise ev.EvalError(f"--detect onsets {det_onset[0]:g}..{det_onset[1]:g} s must end before the "
                           f"episode's end ({steps * lp.control_dt:g} s); give --onset or --duration")
  except (ValueError, OSError) as e:  # PolicyError, EvalError and fault-spec errors are ValueErrors
    return _err(str(e).splitlines()[0] if str(e) else repr(e))

  run_scenario = args.commands is None and (
      args.scenario is not None or (args.fault is not None and rob_only is None) or not (
          args.matrix or args.double or args.detect or args.robustness is not None))
  if args.scenario is not None:
    name, spec = args.scenario, ev.SCENARIOS[args.scenario]
  elif args.fault is not None and rob_only is None:
    name, spec = args.fault, args.fault
  else:
    pf = lp.meta.get("fault") or "none"
    try:
      fixed = faults.parse_spec(pf).deterministic and pf != "none"
    except ValueError:
      fixed = False
    name, spec = ("policy-fault", pf) if fixed else ("seed-sim", ev.SCENARIOS["seed-sim"])
  tag = (name.replace(":", "-").replace(",", "+").replace("@", "_at_") if run_scenario
         else "matrix" if args.matrix else "double" if args.double else "detect" if args.detect
         else "commands" if args.commands is not None else "robustness")
  out = args.out or os.path.join("out", f"eval-{tag}")
  os.makedirs(out, exist_ok=True)
  if not args.out:
    try:
      held.append(run_lock.acquire(out, "eval", say=lambda m: print(m, file=sys.stderr)) and out)
    except (run_lock.RunLocked, OSError) as e:
      return _err(str(e))

  try:
    if run_scenario:
      noise = lp.env_config.init_noise if args.init_noise is None else args.init_noise  # N starts, not one
      E = args.episodes or (32 if noise > 0 else 1)
      say(f"eval: policy {args.policy}, fault {spec!r} vs healthy, {E} episode(s) x {steps * lp.control_dt:g} s, "
          f"backend {args.backend}, init noise {noise:g} rad, seed {args.seed}")
      t0 = time.time()
      res = ev.run_scenario(lp, spec, episodes=E, seed=args.seed, backend=args.backend,
                            duration_s=args.duration, init_noise=noise)
      m = res["metrics"]
      m["scenario"] = name
      m["rollout_s"] = time.time() - t0
      files = plots.scenario_plots(out, res, name)
      import numpy as np
      tr = res["traj"]
      np.savez_compressed(os.path.join(out, "trajectory.npz"),
                          **{k: tr[k] for k in ("t", "qpos", "qvel", "com", "rpy", "joint_vel", "action",
                                                "fell", "valid")})
      files.append(os.path.join(out, "trajectory.npz"))
      if args.video:
        try:
          nr = ev.NativeRobot(lp)
          onsets = np.asarray(res["fault"].onset_s)[0]  # episode 0's failed joints: red from their onset
          failed = [(nr.joints[j], float(onsets[j])) for j in res["failed"]]
          v = video.render_video(os.path.join(out, "rollout"), nr.model,
                                 tr["qpos"][0, : int(tr["valid"][0].sum())], fps=1.0 / lp.control_dt,
                                 failed=failed)
          files.append(v)
          say(f"video: {v}")
        except RuntimeError as e:
          print(f"video skipped: {e}", file=sys.stderr)
      m["files"] = [os.path.basename(f) for f in files] + ["metrics.json"]
      ev.write_json(os.path.join(out, "metrics.json"), m)
      say(ev.scenario_table(m))
      say(f"wrote {out}/metrics.json and {len(files)} files ({m['rollout_s']:.1f} s rollout incl. compile)")
    if args.matrix:
      E = args.episodes or 32
      say(f"eval: fault-tolerance matrix, 25 scenarios x {E} starts x {steps * lp.control_dt:g} s = "
          f"{25 * E} robots in one batch, backend {args.backend}")
      if args.video and not run_scenario:
        print("video skipped: --video renders a scenario run; add --scenario or --fault", file=sys.stderr)
      t0 = time.time()
      res = ev.run_matrix(lp, episodes=E, seed=args.seed, backend=args.backend, duration_s=args.duration,
                          init_noise=args.init_noise, onset_s=onset)
      m = res["metrics"]
      m.update(sched_meta, rollout_s=time.time() - t0)
      plots.matrix_heatmap(os.path.join(out, "matrix.png"), m)
      m["files"] = ["matrix.json", "matrix.png"]
      ev.write_json(os.path.join(out, "matrix.json"), m)
      say(ev.matrix_table(m))
      say(f"wrote {out}/matrix.json and matrix.png ({m['rollout_s']:.1f} s rollout incl. compile)")
    if args.double:
      from mjx_quad.evaluate import pairs as eval_pairs
      E = args.episodes or 4
      n = (1 + len(eval_pairs.pair_conditions())) * E
      say(f"eval: double-fault matrix, healthy + 216 pairs x {E} starts x {steps * lp.control_dt:g} s = "
          f"{n} robots in one batch, backend {args.backend}")
      if args.video and not (run_scenario or args.matrix):
        print("video skipped: --video renders a scenario run; add --scenario or --fault", file=sys.stderr)
      t0 = time.time()
      res = eval_pairs.run_double_matrix(lp, episodes=E, seed=args.seed, backend=args.backend,
                                         duration_s=args.duration, init_noise=args.init_noise, onset_s=onset)
      m = res["metrics"]
      m.update(sched_meta, rollout_s=time.time() - t0)
      m["files"] = ["double.json"]
      ev.write_json(os.path.join(out, "double.json"), m)
      say(eval_pairs.double_table(m))
      say(f"wrote {out}/double.json ({m['rollout_s']:.1f} s rollout{' incl. compile' if args.backend == 'mjx' else ''})")
    if args.detect:
      E, H = args.episodes or 4, args.healthy_episodes or 32
      dur = steps * lp.control_dt
      conds = detect_eval.conditions(args.seed, E, det_onset)
      say(f"eval: fault detector, {len(conds)} fault episodes ({E} per condition, onsets uniform in "
          f"{det_onset[0]:g}..{det_onset[1]:g} s) + {H} healthy x {dur:g} s, backend {args.backend}, seed {args.seed}")
      if args.video and not (run_scenario or args.matrix or args.double):
        print("video skipped: --video renders a scenario run; add --scenario or --fault", file=sys.stderr)
      t0 = time.time()
      data = detect_eval.generate(lp, conds, H, seed=args.seed, backend=args.backend, fault_s=dur,
                                  healthy_s=dur, init_noise=args.init_noise)
      rollout_s, t0 = time.time() - t0, time.time()
      m = detect_eval.evaluate(data, lp.meta, config=det_config)
      noise = lp.env_config.init_noise if args.init_noise is None else args.init_noise
      m.update(policy=os.path.abspath(lp.path), policy_fault=lp.meta.get("fault"), backend=args.backend,
               seed=args.seed, episodes_per_condition=E, onset_s=list(det_onset), duration_s=dur,
               control_dt=lp.control_dt, init_noise=noise, rollout_s=rollout_s, detect_s=time.time() - t0,
               definitions=detect_eval.DEFINITIONS, files=["detect.json"])
      ev.write_json(os.path.join(out, "detect.json"), m)
      say(detect_eval.table(m))
      say(f"wrote {out}/detect.json ({rollout_s:.1f} s rollout{' incl. compile' if args.backend == 'mjx' else ''}, "
          f"{m['detect_s']:.1f} s detector)")
    if args.commands is not None and not under_schedule:
      E = args.episodes or 4
      say(f"eval: command schedule {args.commands!r}, backend {suite_backend}, {E} starts per case, seed {args.seed}")
      t0 = time.time()
      m = command_eval.run_commands(lp, schedule, episodes=E, seed=args.seed, backend=suite_backend,
                                    duration_s=args.duration, init_noise=args.init_noise,
                                    mid_onset_s=cmd_onset, only=cmd_only)
      traj = m.pop("traj")
      m["rollout_s"] = time.time() - t0
      specs = list(m["cases"])
      show = next((i for i, c in enumerate(specs) if "@" in c), min(1, len(specs) - 1))  # a mid-onset fault
      onsets = [None, float(m["mid_onsets_s"][0]) if "@" in specs[show] else 0.0]
      plots.command_tracking(os.path.join(out, "commands.png"), traj, [0, show * E], ["healthy", specs[show]],
                             schedule, onsets)
      m["files"] = ["commands.json", "commands.png"]
      if args.video:  # the plotted fault case's first start, its failed joint red from the onset
        try:
          nr, r = ev.NativeRobot(lp), show * E
          joint, _, _ = specs[show].partition(":")
          failed = [(joint, onsets[1])] if joint in nr.joints else []
          v = video.render_video(os.path.join(out, "commands"), nr.model, traj["qpos"][r, : int(traj["valid"][r].sum())],
                                 fps=1.0 / lp.control_dt, failed=failed)
          m["files"].append(os.path.basename(v))
          say(f"video: {v}")
        except RuntimeError as e:
          print(f"video skipped: {e}", file=sys.stderr)
      ev.write_json(os.path.join(out, "commands.json"), m)
      say(command_eval.table(m))
      say(f"wrote {out}/commands.json, commands.png ({m['rollout_s']:.1f} s)")
    if args.robustness is not None:
      E = args.episodes or 4
      n_cases = len(robustness.case_specs(rob_onset, rob_only))
      say(f"eval: robustness suite, {len(variants)} variant(s) x {n_cases} cases x {E} starts x "
          f"{steps * lp.control_dt:g} s, backend {suite_backend}, seed {args.seed}")
      t0 = time.time()
      m = robustness.run_suite(lp, variants, episodes=E, seed=args.seed, backend=suite_backend,
                               duration_s=args.duration, init_noise=args.init_noise,
                               mid_onset_s=rob_onset, only=rob_only, say=say)
      m.update(sched_meta, rollout_s=time.time() - t0)
      text = robustness.variant_table(variants) + "\n\n" + robustness.table(m)
      with open(os.path.join(out, "robustness.txt.tmp"), "w") as f:
        f.write(text + "\n")
      os.replace(os.path.join(out, "robustness.txt.tmp"), os.path.join(out, "robustness.txt"))
      m["files"] = ["robustness.json", "robustness.txt"]
      if m["variants"]:
        plots.robustness_heatmap(os.path.join(out, "robustness.png"), m)
        m["files"].append("robustness.png")
      ev.write_json(os.path.join(out, "robustness.json"), m)
      say(text)
      say(f"wrote {out}/{', '.join(m['files'])} ({m['rollout_s']:.1f} s)")
  except ev.EvalError as e:
    return _err(str(e))
  return 0


if __name__ == "__main__":
  sys.exit(main())
