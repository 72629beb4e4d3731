"""When a run is done, and which policy is its best: host-side rules over eval summaries.

`GaitStop` follows every learner's gait evals (`gait_eval.summary` dicts): a learner
has reached its gait when its worst-case success rate is >= `threshold` in
`consecutive` evals in a row; its time to gait is the wall-clock and env-step count
of the eval that completed the streak. It also keeps each learner's best eval by
`gait_eval.score`, so the runner exports the best policy, not the last. Pure Python
state, no jax: the runner calls `update` after each eval.
"""
from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence

from mjx_quad.evaluate import gait as gait_eval


class GaitStop:
  def __init__(self, num_learners: int, threshold: float = 0.95, consecutive: int = 2):
    self.threshold = threshold
    self.consecutive = consecutive
    self.streak = [0] * num_learners
    self.reached: List[Optional[Dict[str, float]]] = [None] * num_learners
    self.best: List[Optional[Dict[str, Any]]] = [None] * num_learners

  def update(self, summaries: Sequence[Dict[str, float]], wall_s: float, env_steps: int) -> List[int]:
    """Folds in one eval per learner; returns the learners whose best eval improved."""
    improved = []
    for i, s in enumerate(summaries):
      ok = s["min_success"] >= self.threshold
      self.streak[i] = self.streak[i] + 1 if ok else 0
      if self.reached[i] is None and self.streak[i] >= self.consecutive:
        self.reached[i] = {"wall_s": wall_s, "env_steps": env_steps}
      b = self.best[i]
      if b is None or gait_eval.score(s) > gait_eval.score(b["summary"]):
        self.best[i] = {"summary": dict(s), "wall_s": wall_s, "env_steps": env_steps}
        improved.append(i)
    return improved

  @property
  def all_reached(self) -> bool:
    return all(r is not None for r in self.reached)

  def best_learner(self) -> int:
    """The learner to export: reached its gait soonest; else the best score."""
    done = [i for i, r in enumerate(self.reached) if r is not None]
    if done:
      return min(done, key=lambda i: self.reached[i]["wall_s"])
    scored = [i for i, b in enumerate(self.best) if b is not None]
    if not scored:
      return 0
    return max(scored, key=lambda i: gait_eval.score(self.best[i]["summary"]))
