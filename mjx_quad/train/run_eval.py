"""A run's gait eval on the host: evaluate, keep each learner's best policy, export it, remix the faults.

The runner (mjx_quad/train/runner.py) calls `evaluate` whenever an eval is due. It runs
`Trainer.run_evaluation` on the training state, feeds the summaries to the stop rule
(`stopping.GaitStop.update`) and, where the run exports its best policy (stop_on='gait', process 0),
keeps a host snapshot of each learner's best eval so far (`Best`) and exports the best learner's to
RUN/policy (with export_all every learner's also to RUN/members/m<i>/policy). A policy that fails
to write is one line (the previous one stays; the export is tried again at the next eval) and
training goes on. With --fault-balance / --curriculum it sets each learner's next fault mix from
its eval (`remix`, fault_mix.py). It returns the new state and the metrics.jsonl record; the
runner writes the record and prints `line(record)`.

Every function takes its state as arguments and returns what changed: `Best` and the GaitStop are
the only objects updated in place, and both are the caller's.
"""
from __future__ import annotations

import dataclasses
import os
from typing import Any, Callable, Dict, List, Optional, Tuple

import jax
import numpy as np

from mjx_quad.evaluate import gait as gait_eval
from mjx_quad.train import checkpoint, fault_mix, run_log, stopping
from mjx_quad.train.run_dir import POLICY_SUBDIR, export_learner, snapshot


@dataclasses.dataclass
class Best:
  """Each learner's best eval so far, learner -> (host snapshot, export extras), and the learner
  whose best is in RUN/policy (None: none yet, or its export failed)."""
  snaps: Dict[int, Any] = dataclasses.field(default_factory=dict)
  exported: Optional[int] = None


def iteration_of(ts) -> int:
  """The training state's iteration count (a population's largest), on the host."""
  return int(np.max(jax.device_get(ts.iteration)))


def per_learner(trainer, m) -> List[Dict[str, Any]]:
  """An eval's {metric: [C] or [P, C]} on the host -> one {metric: [C]} per learner."""
  return [{k: np.asarray(v)[i] for k, v in m.items()} for i in range(trainer.population)] if trainer.population else [m]


def soft_export(warn: Callable[..., None], *args) -> bool:
  """export_learner(*args); a failed write is one line (the previous policy stays) and training goes on."""
  try:
    export_learner(*args)
    return True
  except checkpoint.CheckpointError as e:
    warn(f"error: {e}; training goes on")
    return False


def remix(trainer, ts, env_config, tc, per) -> Tuple[Any, List[Dict[str, Any]]]:
  """Balanced sampling / curriculum: each learner's next fault mix from its eval (fault_mix.py).
  Returns the state with the new mix and one record per learner."""
  _, scale = trainer.fault_mix_of(ts)
  new = [fault_mix.update(env_config.fault_sampler, tc.fault_balance, tc.curriculum, p["success"],
                          scale[i] if tc.curriculum else 0.0) for i, p in enumerate(per)]
  ts = trainer.set_fault_mix(ts, np.stack([w for w, _, _ in new]), np.array([s for _, s, _ in new]))
  return ts, [{"fault_share": float(1.0 - w[0]), "onset_scale": float(s), "level": float(lv),
               "success": [float(x) for x in fault_mix.matrix_success(p["success"])],
               "top": [trainer.gait.cases[c] for c in np.argsort(-w[1:])[:3] + 1]}
              for (w, s, lv), p in zip(new, per)]


def evaluate(trainer, ts, gait: stopping.GaitStop, best: Best, *, env_config, tc, actor_avg: float,
             out_dir: str, wall_s: float, env_steps: int, starts: int, export_best: bool, export_all: bool,
             warn: Callable[..., None]) -> Tuple[Any, Dict[str, Any]]:
  """One gait eval (module docstring); starts: Trainer.eval_inputs (a confirming eval: fresh starts).
  export_best: keep and export the best policies (stop_on='gait', process 0). Returns (state, record)."""
  per = per_learner(trainer, jax.device_get(trainer.run_evaluation(ts, starts=starts)))
  summaries = [gait_eval.summary(x, trainer.gait.cases) for x in per]
  improved = gait.update(summaries, wall_s, env_steps)
  if export_best:
    it_now = iteration_of(ts)
    for i in improved:  # host copies of each learner's best policy so far
      best.snaps[i] = (snapshot(trainer, ts, i),
                       {"eval": summaries[i], "checkpoint": {"iteration": it_now, "env_steps": env_steps}})
      if export_all and trainer.population:
        soft_export(warn, os.path.join(out_dir, "members", f"m{i}", POLICY_SUBDIR), trainer, best.snaps[i][0],
                    i, best.snaps[i][1])
    b = gait.best_learner()
    if b in improved or b != best.exported:  # a failed export is tried again at the next eval
      ok = soft_export(warn, os.path.join(out_dir, POLICY_SUBDIR), trainer, best.snaps[b][0], b, best.snaps[b][1])
      best.exported = b if ok else None
  rec = {"eval": True, "wall_s": wall_s, "env_steps": env_steps, "cases": trainer.gait.cases,
         "learners": summaries, "confirming": bool(starts),
         "reached": [r is not None for r in gait.reached]}
  if actor_avg > 0:  # policy averaging: the online actor's eval beside it, for comparison
    rec["online_learners"] = [gait_eval.summary(x, trainer.gait.cases)
                              for x in per_learner(trainer, jax.device_get(trainer.run_evaluation(ts, True, starts)))]
  if trainer.mixing:
    ts, rec["fault_mix"] = remix(trainer, ts, env_config, tc, per)
  return ts, rec


def line(rec: Dict[str, Any]) -> str:
  """The console line of an eval record."""
  return (run_log.eval_line(rec["wall_s"], rec["learners"], rec["cases"])
          + (" (confirming: fresh starts)" if rec["confirming"] else "")
          + ("" if "online_learners" not in rec else
             " | online actor min " + " ".join(f"{s['min_success']:.0%}" for s in rec["online_learners"])))
