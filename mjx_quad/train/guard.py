"""The divergence guard: a learner's TD3 state never takes a non-finite value.

    GuardState   the learner's last finite TD3 state and its restore counters (part of TrainState)
    check        after an iteration's G updates: keep them, or restore the last finite state
    report       on the host, from a metrics record: the console line and the stop reason

Inside the jitted iteration, with no host sync: when the iteration's critic or actor loss, or any
floating-point leaf of the updated TD3 state (online and target parameters, the average, Adam's
moments), is not finite, the whole block of G updates is dropped by a per-learner `jnp.where`
select, and the learner goes on from its last finite state (the state after its last finite
iteration, or the one it was resumed from); its RNG moves on, so the retry draws new minibatches.
A population's members are selected one by one (the select is vmapped): a member that diverges
leaves the others' values exactly as they would be without it.

Counters (int32, per learner): `restores` (this process's restores), `streak` (restores in a row,
0 after a finite iteration) and `worst` (the longest streak so far). A learner has diverged once
`worst` reached TrainConfig.max_restores, which the host reads at its next log (`report`): the run
stops when every learner has. K is not part of the compiled iteration (a resume may change it).
The last finite state is not checkpointed: a checkpoint holds the (always finite) agent, and a
resume starts the guard anew.
"""
from __future__ import annotations

from typing import Any, Dict, Optional, Sequence, Tuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from mjx_quad.agent import td3

LOSSES = ("critic_loss", "actor_loss")  # the update metrics that must be finite


@flax.struct.dataclass
class GuardState:
  last_finite: td3.TD3State  # the TD3 state after the last iteration whose updates were finite
  restores: jax.Array        # int32: restores so far (this process)
  streak: jax.Array          # int32: restores in a row
  worst: jax.Array           # int32: the longest streak so far


def init(agent: td3.TD3State) -> GuardState:
  """A guard whose last finite state is `agent` (copied: the state is donated), counters 0."""
  zero = lambda: jnp.zeros_like(agent.num_updates)  # three buffers (called eagerly, each is donated)
  return GuardState(last_finite=jax.tree.map(jnp.copy, agent), restores=zero(), streak=zero(), worst=zero())


def all_finite(tree) -> jax.Array:
  """True when every floating-point leaf of `tree` is finite everywhere."""
  leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.inexact)]
  return jnp.all(jnp.stack(leaves)) if leaves else jnp.bool_(True)


def check(guard: GuardState, agent: td3.TD3State,
          update_metrics: Dict[str, jax.Array]) -> Tuple[td3.TD3State, GuardState, Dict[str, jax.Array]]:
  """(the agent to keep, the new guard, guard metrics) after an iteration's updates gave `agent`."""
  ok = all_finite(agent) & all_finite({k: update_metrics[k] for k in LOSSES if k in update_metrics})
  kept = jax.tree.map(lambda new, old: jnp.where(ok, new, old), agent, guard.last_finite)
  bad = (~ok).astype(jnp.int32)
  streak = jnp.where(ok, 0, guard.streak + 1)
  guard = GuardState(last_finite=kept, restores=guard.restores + bad, streak=streak,
                     worst=jnp.maximum(guard.worst, streak))
  return kept, guard, {"guard/restored": bad, "guard/restores": guard.restores,
                       "guard/streak": guard.streak, "guard/worst_streak": guard.worst}


def report(rec: Dict[str, Any], seen: Sequence[float], max_restores: int) -> Tuple[Optional[str], Optional[str], list]:
  """From a host metrics record (`run_log.host_record`: floats, or lists per learner): (a console
  line when a learner was restored since the counts `seen`, else None; the stop reason when every
  learner has diverged, else None; the counts now)."""
  restores = np.atleast_1d(np.asarray(rec["guard/restores"], np.float64))
  streak = np.atleast_1d(np.asarray(rec["guard/streak"], np.float64))
  diverged = np.atleast_1d(np.asarray(rec["guard/worst_streak"], np.float64)) >= max_restores
  seen = np.zeros_like(restores) if len(seen) != len(restores) else np.asarray(seen, np.float64)
  line = stop = None
  if np.any(restores > seen):
    who = np.flatnonzero(restores > seen)
    many = len(restores) > 1
    line = ("  divergence guard: non-finite losses or parameters; "
            + (f"learner {', '.join(map(str, who))}" if many else "the learner")
            + " went back to its last finite state (restores "
            + " ".join(f"{int(r)}" for r in restores) + ", in a row " + " ".join(f"{int(s)}" for s in streak) + ")")
    if many and np.any(diverged) and not np.all(diverged):
      line += (f"; diverged ({max_restores} in a row): learner {', '.join(map(str, np.flatnonzero(diverged)))}, "
               "the run goes on until every learner has")
  if np.all(diverged):
    stop = (f"diverged: {max_restores} restores in a row to the last finite state"
            + (" by every learner" if len(restores) > 1 else "")
            + " (non-finite losses or parameters; TrainConfig.max_restores, --max-restores)")
  return line, stop, restores.tolist()
