"""When a run is done, and which policy is its best: host-side rules over eval summaries.

`GaitStop` follows every learner's gait evals (`gait_eval.summary` dicts): a learner
has reached its gait when its worst-case success rate is >= `threshold` in
`consecutive` evals in a row; its time to gait is the wall-clock and env-step count
of the eval that completed the streak. It also keeps each learner's best eval by
`gait_eval.score`, so the runner exports the best policy, not the last. Pure Python
state, no jax: the runner calls `update` after each eval.

A pass is confirmed sooner (`confirm_soon`, set by the runner with stop_on 'gait'): once an eval
leaves a learner that has not reached its gait with a streak begun, `confirm_next` is set and the
runner runs the next eval at the next iteration boundary, not a whole eval period later, on fresh
starts (`Trainer.eval_inputs`: another key, so the evals of a streak are independent samples). The
stop still needs `consecutive` evals in a row, each >= `threshold` on every case; a failed
confirmation returns to the period. The rule is the pure function `confirm_next`: at most
`consecutive` minus one evals back to back (so a population whose learners pass in turn cannot
chain evals without end), and none where the stop needs more than MAX_BACK_TO_BACK + 1 evals (a
large gait_consecutive is `precise`'s way of training on to the time cap: back-to-back evals would
leave it no time to train).
"""
from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence

from mjx_quad.evaluate import gait as gait_eval

MAX_BACK_TO_BACK = 4  # confirming evals in a row at most (gait_consecutive <= 5 confirms sooner)


def confirm_next(streak: Sequence[int], reached: Sequence[Optional[Dict[str, float]]], consecutive: int,
                 back_to_back: int) -> bool:
  """Whether the next eval should run at the next iteration, confirming this one: some learner that
  has not reached its gait has passed (a streak > 0, short of `consecutive`), and fewer than
  `consecutive` - 1 evals have run back to back so far (`back_to_back`: this eval's place in the
  chain, 0 for one the period brought). Never where `consecutive` - 1 > MAX_BACK_TO_BACK."""
  chain = consecutive - 1
  if chain > MAX_BACK_TO_BACK or back_to_back >= chain:
    return False
  return any(r is None and s > 0 for s, r in zip(streak, reached))


class GaitStop:
  def __init__(self, num_learners: int, threshold: float = 0.95, consecutive: int = 2,
               confirm_soon: bool = False):
    self.threshold = threshold
    self.consecutive = consecutive
    self.confirm_soon = confirm_soon
    self.confirm_next = False  # the next eval confirms the last: at the next iteration, on fresh starts
    self.back_to_back = 0      # evals in a row that each confirmed the one before
    self.streak = [0] * num_learners
    self.reached: List[Optional[Dict[str, float]]] = [None] * num_learners
    self.best: List[Optional[Dict[str, Any]]] = [None] * num_learners

  def update(self, summaries: Sequence[Dict[str, float]], wall_s: float, env_steps: int) -> List[int]:
    """Folds in one eval per learner; returns the learners whose best eval improved. An eval after
    `confirm_next` was set is taken as the confirming one (the runner runs it at once)."""
    self.back_to_back = self.back_to_back + 1 if self.confirm_next else 0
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
    self.confirm_next = self.confirm_soon and confirm_next(self.streak, self.reached, self.consecutive,
                                                           self.back_to_back)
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
