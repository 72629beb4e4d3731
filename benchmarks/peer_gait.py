"""The peers' yardstick: Brax's eval return plus the project's gait eval, of one policy, in one call.

`GaitEvaluator` is Brax's `acting.Evaluator` (deterministic actions, `num_eval_envs` robots, one
episode each: `eval/episode_reward`) whose `run_evaluation(params, ...)` then runs the project's
gait eval (`mjx_quad.evaluate.gait.GaitEval`: `episodes` fixed starts per case of
`gait_eval.cases_for(env_config)`, one whole episode, no noise, no auto-reset) on the SAME
deterministic policy, `eval_policy_fn(params)`, and adds `gait/*` entries to the metrics:
  gait/success       `gait_eval.summary`'s min_success (the worst case: what the stop rule tests)
  gait/mean_success  mean over the cases; gait/speed: mean speed (m/s) of the robots up at T
  gait/eval_s        seconds the gait eval took (its first call includes its compilation, unless
                     compiled beside the return eval)
  gait/compile_s     compile_parts 'parallel', first eval only: seconds of the gait eval's compile,
                     run in a thread beside Brax's return eval (its compile and run)
`compile_parts` ('serial' | 'parallel', `run.py --peer-eval-compile`) is how the yardstick's first
eval compiles its two parts: one after the other, as the return eval and then the gait eval are
first called (GPU runs before 2026-12-24), or the gait eval ahead of time in a thread beside the
return eval (XLA compiles outside the GIL: the two overlap on a host with spare cores). Every
method of a run gets the same; the evals' values do not depend on it.
Ours builds one directly; Brax's SAC and PPO build `acting.Evaluator` themselves and call
`run_evaluation` right before every `progress_fn`, so `evaluators(...)` swaps the class for the
duration of their `train()`: the gait eval then sees exactly the params the return eval judged.
(Brax 0.14.2's PPO also has a `policy_params_fn(step, make_policy, params)` callback, but SAC has
none, and PPO calls it after `progress_fn` at step 0 and before it later; one hook serves both.)

Observations: the Brax eval env is `training.wrap(KeepMetrics(QuadrupedEnv(env_config)))`, whose
wrappers pass the base env's `obs` through unchanged; the gait eval steps `QuadrupedEnv(env_config)`
itself and feeds `state.obs` to the policy, so both see the same raw observation. Normalisation is
the policy's own: Brax's `make_policy` normalises inside (normalize_observations=True), ours
through `Trainer.policy(actor, obs_stats, obs)`.
"""
from __future__ import annotations

import contextlib
import functools
import time
from typing import Any, Callable, Dict, Iterator, List, Optional

import jax
from brax.training import acting

from mjx_quad.train import background
from mjx_quad.evaluate import gait as gait_eval
from mjx_quad.config import EnvConfig, TrainConfig
from mjx_quad.sim.env import QuadrupedEnv

GAIT_SUCCESS = TrainConfig().gait_success  # 0.95: "gait reached" (the training stop rule's level)
METRICS = {"gait_success": "gait/success", "gait_mean_success": "gait/mean_success",
           "gait_speed": "gait/speed", "gait_eval_s": "gait/eval_s", "gait_compile_s": "gait/compile_s"}
COMPILE_PARTS = ("serial", "parallel")


def check_compile_parts(compile_parts: str) -> str:
  """`compile_parts` itself; one not in COMPILE_PARTS is a one-line ValueError."""
  if compile_parts not in COMPILE_PARTS:
    raise ValueError(f"compile_parts must be one of {COMPILE_PARTS}, got {compile_parts!r}")
  return compile_parts


def default_compile_parts(compile_parts: Optional[str] = None, has_gpu: Optional[bool] = None) -> str:
  """`compile_parts`, or where None 'parallel' on a GPU (GPU run 18, H100: ours' step-0 eval ended
  at 35.7 s instead of 53.3 s, the gait eval's 15.9-s compile beside the return eval) and 'serial'
  on the CPU (there the two compiles would share its cores)."""
  if compile_parts is None:
    has_gpu = jax.default_backend() != "cpu" if has_gpu is None else has_gpu
    return "parallel" if has_gpu else "serial"
  return check_compile_parts(compile_parts)


def make_gait(env_config: EnvConfig, episodes: int) -> gait_eval.GaitEval:
  """The gait eval of `env_config`'s scenario (seed: FR_knee:free from t = 0, and healthy)."""
  return gait_eval.GaitEval(QuadrupedEnv(env_config), gait_eval.cases_for(env_config), episodes)


class GaitEvaluator(acting.Evaluator):
  """`acting.Evaluator` + the gait eval of the same policy (module docstring)."""

  def __init__(self, eval_env, eval_policy_fn: Callable, num_eval_envs: int, episode_length: int,
               action_repeat: int, key: jax.Array, *, gait: gait_eval.GaitEval,
               compile_parts: str = "serial"):
    self.compile_parts = check_compile_parts(compile_parts)
    super().__init__(eval_env, eval_policy_fn, num_eval_envs=num_eval_envs,
                     episode_length=episode_length, action_repeat=action_repeat, key=key)
    self.gait = gait
    # Brax builds the first eval state from an uncommitted key, and every later one comes out of an
    # eval on committed params: committed. Placed once here, every eval sees the same placement;
    # otherwise the second eval compiles Brax's eval unroll again (11 s at 4 robots on the 2-core CPU)
    # for every method: the yardstick's cost, not the method's
    self._eval_state_to_donate = jax.device_put(self._eval_state_to_donate, jax.local_devices()[0])
    unused_key = jax.random.PRNGKey(0)  # deterministic policies ignore their sampling key

    def run(params, inputs):
      policy = eval_policy_fn(params)
      return gait.run(lambda obs: policy(obs, unused_key)[0], inputs)

    self._gait_run = jax.jit(run)
    self._gait_exe = None  # 'parallel': the gait eval's executable, compiled beside the first return eval

  def compile_gait(self, params):
    """The gait eval's executable for `params` (placed as run_evaluation places them)."""
    return self._gait_run.lower(params, self.gait.inputs).compile()

  def run_evaluation(self, policy_params, training_metrics, aggregate_episodes: bool = True):
    # one placement for every call: Brax's params come with a SingleDeviceSharding at step 0 and a
    # 1-device NamedSharding after a pmapped epoch, which would compile the gait eval twice
    params = jax.device_put(policy_params, jax.local_devices()[0])
    ahead = None
    if self.compile_parts == "parallel" and self._gait_exe is None:
      ahead = background.Background(self.compile_gait, params)
    try:
      metrics = super().run_evaluation(params, training_metrics, aggregate_episodes)
    finally:  # an error or Ctrl-C in the return eval leaves no compile running behind it
      if ahead is not None:
        ahead.join()
    extra = {}
    if ahead is not None:
      self._gait_exe = ahead.wait()
      extra["gait/compile_s"] = ahead.seconds
    t = time.perf_counter()
    out = (self._gait_exe or self._gait_run)(params, self.gait.inputs)
    s = gait_eval.summary(jax.device_get(out), self.gait.cases)
    return {**metrics, "gait/success": s["min_success"], "gait/mean_success": s["mean_success"],
            "gait/speed": s["mean_speed"], "gait/eval_s": time.perf_counter() - t, **extra}


@contextlib.contextmanager
def evaluators(gait: gait_eval.GaitEval, compile_parts: str = "serial") -> Iterator[None]:
  """While active, `acting.Evaluator(...)` (as Brax's trainers call it) builds a GaitEvaluator."""
  check_compile_parts(compile_parts)
  original = acting.Evaluator
  acting.Evaluator = functools.partial(GaitEvaluator, gait=gait, compile_parts=compile_parts)
  try:
    yield
  finally:
    acting.Evaluator = original


def point(metrics: Dict[str, Any]) -> Dict[str, float]:
  """The gait fields of one curve point from an evaluation's metrics."""
  return {k: float(metrics[m]) for k, m in METRICS.items() if m in metrics}


def summary(points: List[Dict[str, float]], gait: gait_eval.GaitEval) -> Dict[str, Any]:
  """time_to_gait_s / env_steps_to_gait: t and env steps of the first eval whose worst-case success
  >= GAIT_SUCCESS (None: never); the best success and the speed at it."""
  judged = [p for p in points if "gait_success" in p]
  best = max(judged, key=lambda p: p["gait_success"], default={})
  first = next((p for p in judged if p["gait_success"] >= GAIT_SUCCESS), None)
  return {"time_to_gait_s": None if first is None else first["t"],
          "env_steps_to_gait": None if first is None else first.get("env_steps"),
          "best_gait_success": best.get("gait_success"), "gait_speed_at_best": best.get("gait_speed"),
          "final_gait_success": judged[-1]["gait_success"] if judged else None,
          "gait_success_level": GAIT_SUCCESS, "gait_cases": list(gait.cases), "gait_episodes": gait.episodes}
