"""Ours' start-up under XLA compile options: one Markdown row per variant of
benchmarks/gpu/startup_xla_options.sh (a `run.py --suite peers --peer-methods ours` JSON each).

  python benchmarks/gpu/summarize_startup.py NAME=JSON [NAME=JSON ...]

Per variant, from ours' peer row: its XLA options (`--peer-ours-xla-options`) and the yardstick's
eval compile where not serial (`--peer-eval-compile`), a split iteration
(`--peer-ours-split-iteration`), setup (up to init's end), the iteration's
compile and when training began (init run and the iteration compiled; train_first compiles it
beside init, from iteration_compile_start_s), when the step-0 eval (in its thread) ended and its
two parts' seconds (Brax's return eval, the gait eval: each with its compile), the first
trained eval (t, env steps, return), when the return target came, and the training env steps/s:
the median over its epochs after the first (the first trains beside the step-0 eval, which shares
the card), or the first's, marked *, where there is no other. Only ours' jits get the options: the
shared evaluator and its compile keep XLA's defaults. A file without ours' row (a variant that
failed) gets a row saying so; the others still print.
"""
import json
import statistics
import sys


def row(name, path):
  """The variant's Markdown row; a file that is not a peers run with ours' row (a variant that
  failed) gets a row saying so, so the other variants' rows still print."""
  try:
    with open(path) as f:
      run = json.load(f)
    ours = [r for r in run["rows"] if r.get("row") == "peer" and r.get("method") == "ours_td3"]
    if not ours:
      return f"| {name} | no ours_td3 peer row in {path} (see its .txt) |" + " - |" * 8
    r = ours[0]
    c, pts = r["config"], r["curve"]
  except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
    return f"| {name} | {path} is not a run.py peers JSON ({type(e).__name__}: {e}) |" + " - |" * 8
  step0 = next((p for p in pts if p["env_steps"] == 0), None)
  trained = [p for p in pts if p["env_steps"] > 0]
  first = trained[0] if trained else None
  sps = r.get("epoch_sps") or []
  # the first epoch trains on beside the step-0 eval (its thread shares the card): the later ones
  # are the training's own rate, the first stands in only where there is no other (marked *)
  rate = statistics.median(sps[1:]) if len(sps) > 1 else (sps[0] if sps else None)
  shared = len(sps) == 1
  compile_s, setup_s, start_s = c.get("iteration_compile_s"), c.get("setup_s"), c.get("iteration_compile_start_s")
  began = None  # training began once init had run and the iteration had compiled (after init, or beside it)
  if compile_s is not None and setup_s is not None:
    began = max(setup_s, start_s + compile_s) if start_s is not None else setup_s + compile_s

  def s(x, f="{:.1f} s"):
    return "-" if x is None else f.format(x)

  opts = ", ".join(c.get("xla_options") or []) or "(XLA defaults)"
  if c.get("eval_compile", "serial") != "serial":
    opts += f"; eval compile {c['eval_compile']}"
  if c.get("split_iteration"):
    opts += "; split iteration"
  parts = "-"  # the step-0 eval's two parts: Brax's return eval, then (or beside it) the gait eval
  if step0 and "return_eval_s" in step0:
    parts = f"{step0['return_eval_s']:.1f} s, {step0.get('gait_eval_s', float('nan')):.1f} s"
    if "gait_compile_s" in step0:
      parts += f" (its compile {step0['gait_compile_s']:.1f} s beside)"
  return (f"| {name} | {opts} | {s(setup_s)} | "
          f"{s(compile_s)} | {s(began)} | {s(step0 and step0['t'])} | {parts} | "
          + ("-" if first is None else f"{first['t']:.1f} s, {first['env_steps'] / 1e6:.2f} M, {first['eval_return']:.2f}")
          + f" | {s(r.get('time_to_target_s'))} | {s(rate, '{:,.0f}')}{' *' if shared else ''} |")


HEADER = ("| variant | ours' XLA options | setup | iteration compile | training from | step-0 eval done | "
          "step-0 return eval, gait eval | first trained eval: t, env steps, return | return target at | "
          "training env steps/s |\n"
          "| --- | --- | ---: | ---: | ---: | ---: | --- | --- | ---: | ---: |")


def main(argv=None):
  args = sys.argv[1:] if argv is None else argv
  if not args or any("=" not in a for a in args):  # usage: a one-line error
    raise SystemExit("usage: summarize_startup.py NAME=JSON [NAME=JSON ...]")
  lines = [HEADER] + [row(*a.split("=", 1)) for a in args]
  print("\n".join(lines))
  return 0


if __name__ == "__main__":
  sys.exit(main())
