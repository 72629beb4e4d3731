"""Multi-device (and multi-host) training by GSPMD: `jax.jit` with shardings.

    mesh = make_mesh("all")                              # one axis 'd' over jax.devices()
    trainer = Trainer(env_cfg, td3_cfg, train_cfg, num_shards=mesh.size)
    shardings = shard(trainer, mesh)                     # trainer.init / .iteration now sharded

Layout (`state_shardings`): the robots (`env_state`, `noise`, `learner_return`, [N, ...]) and the replay
buffer ([S, capacity/S, ...], one ring per device) are split along their leading axis over
the mesh axis 'd'; everything else (agent params, targets, Adam states, obs statistics, rng,
counters, the recent-returns ring) is replicated. XLA's SPMD partitioner then runs each
device's N/S robots on that device, each device inserts into and samples from its own ring
(no buffer traffic between devices), and the TD3 update of a minibatch split along B
all-reduces the gradients, so the replicated params stay identical on every device.
Sums and means over robots (obs statistics, episode counters) become all-reduces: results
equal the single-device ones up to float summation order.

Multi-host: one process per host, every process runs the same program on the global mesh
(`maybe_initialize_distributed` first, before anything touches a device). Host-side
decisions (log, checkpoint, stop) must agree between processes: `agree` gathers them.
"""
from __future__ import annotations

import dataclasses
import os
import re
from typing import Any, Dict, Iterable, Optional, Union

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

AXIS = "d"
# TrainState fields split over the devices along their leading axis; the rest is replicated.
SHARDED_FIELDS = ("env_state", "noise", "learner_return", "buffer")


# ----- process group ----------------------------------------------------------------------
def _tasks_per_node_is_one(value: Optional[str]) -> bool:
  """SLURM_STEP_TASKS_PER_NODE / SLURM_TASKS_PER_NODE ('1(x4)', '1,1', '2(x2)') all ones?"""
  if not value:
    return False
  return all(re.fullmatch(r"1(\(x\d+\))?", part.strip()) for part in value.split(","))


def _multi_process_env() -> Optional[str]:
  """Which launcher says this is one of several processes: 'jax', 'slurm', 'ompi' or None."""
  e = os.environ
  if e.get("JAX_COORDINATOR_ADDRESS") and int(e.get("JAX_NUM_PROCESSES", "1")) > 1:
    return "jax"
  if all(k in e for k in ("SLURM_JOB_ID", "SLURM_STEP_NODELIST", "SLURM_NTASKS", "SLURM_PROCID",
                          "SLURM_LOCALID")) and int(e["SLURM_NTASKS"]) > 1:
    return "slurm"
  if "OMPI_MCA_orte_hnp_uri" in e and int(e.get("OMPI_COMM_WORLD_SIZE", "1")) > 1:
    return "ompi"
  return None


def maybe_initialize_distributed() -> bool:
  """`jax.distributed.initialize()` when launched as one of several processes; True if it did.

  Recognised launches (no-op otherwise, e.g. a plain `python train.py` or a 1-task Slurm job):
    JAX_COORDINATOR_ADDRESS=host:port JAX_NUM_PROCESSES=P JAX_PROCESS_ID=i  (set by hand)
    Slurm (srun, SLURM_NTASKS > 1) and Open MPI (mpirun, OMPI_COMM_WORLD_SIZE > 1), which jax
    detects itself (jax/_src/clusters).
  One process per host is the intended layout: it sees all its host's devices. jax's own
  Slurm/OMPI detection restricts each process to ONE local device (local rank = device id),
  meant for one process per GPU; when the launcher runs a single task per node we keep all
  local devices visible instead. JAX_LOCAL_DEVICE_IDS (read by jax) overrides either way.
  Must run before any jax call that starts a backend (jax.devices(), an array, a jit).
  """
  kind = _multi_process_env()
  if kind is None:
    return False
  e = os.environ
  if kind == "jax":
    jax.distributed.initialize(coordinator_address=e["JAX_COORDINATOR_ADDRESS"],
                               num_processes=int(e["JAX_NUM_PROCESSES"]),
                               process_id=int(e.get("JAX_PROCESS_ID", "0")))
    return True
  one_per_node = (_tasks_per_node_is_one(e.get("SLURM_STEP_TASKS_PER_NODE") or e.get("SLURM_TASKS_PER_NODE"))
                  if kind == "slurm" else e.get("OMPI_COMM_WORLD_LOCAL_SIZE") == "1")
  if one_per_node and not e.get("JAX_LOCAL_DEVICE_IDS"):
    try:  # resolve address / count / id as jax would, without its one-device-per-process rule
      from jax._src import clusters
      addr, count, pid, _ = clusters.ClusterEnv.auto_detect_unset_distributed_params(
          None, None, None, (), kind, 300)
    except Exception:  # private API moved: fall back to jax's defaults
      addr = None
    if addr is not None:
      jax.distributed.initialize(coordinator_address=addr, num_processes=count, process_id=pid,
                                 cluster_detection_method="deactivate")
      return True
  jax.distributed.initialize()
  return True


def is_main_process() -> bool:
  return jax.process_index() == 0


# ----- mesh ---------------------------------------------------------------------------------
def make_mesh(devices: Union[str, int] = 1) -> Mesh:
  """A 1-D mesh (axis 'd') over `jax.devices()`: 'all' of them or the first N."""
  available = jax.devices()
  if isinstance(devices, str) and devices.strip().lower() == "all":
    n = len(available)
  else:
    try:
      n = int(devices)
      if isinstance(devices, float) and devices != n:
        raise ValueError
    except (TypeError, ValueError):
      raise ValueError(f"--devices {devices!r}: expected 'all' or a number of devices") from None
    if n <= 0:
      raise ValueError(f"--devices {devices}: must be 'all' or a positive number of devices")
    if n > len(available):
      raise ValueError(f"--devices {devices}: only {len(available)} {available[0].platform} "
                       f"device(s) available")
  if jax.process_count() > 1 and n != len(available):
    raise ValueError(f"--devices {devices}: with {jax.process_count()} processes the mesh must span "
                     f"all {len(available)} devices: use --devices all")
  # Mesh(...) keeps the Auto axis type (GSPMD propagation); jax.make_mesh defaults to
  # Explicit axes in these jax versions, which would change how unannotated ops are typed.
  return Mesh(np.asarray(available[:n]), (AXIS,))


def replicated(mesh: Mesh) -> NamedSharding:
  return NamedSharding(mesh, P())


# ----- shardings ----------------------------------------------------------------------------
def state_shardings(abstract_state, mesh: Mesh):
  """NamedShardings for a TrainState (or its eval_shape): SHARDED_FIELDS on axis 0, rest P()."""
  rep = replicated(mesh)
  split = NamedSharding(mesh, P(AXIS))

  def leaf(name):
    def fn(x):
      if np.ndim(x) == 0:
        return rep
      if x.shape[0] % mesh.size:
        raise ValueError(f"TrainState.{name}: leading axis {x.shape[0]} is not divisible by "
                         f"{mesh.size} devices")
      return split
    return fn

  updates = {}
  for f in dataclasses.fields(abstract_state):
    sub = getattr(abstract_state, f.name)
    updates[f.name] = jax.tree.map(leaf(f.name) if f.name in SHARDED_FIELDS else (lambda _: rep), sub)
  return abstract_state.replace(**updates)


def shard(trainer, mesh: Mesh):
  """Replaces trainer.init / trainer.iteration by GSPMD-sharded jits over `mesh`.

  Returns the TrainState shardings (also kept as trainer.state_shardings, with trainer.mesh).
  The Trainer must have been built with num_shards = mesh.size (one replay ring per device).
  """
  if trainer.num_shards != mesh.size:
    raise ValueError(f"Trainer has {trainer.num_shards} replay shards but the mesh has "
                     f"{mesh.size} devices; build it with num_shards={mesh.size}")
  abstract = jax.eval_shape(trainer._init, jax.ShapeDtypeStruct((2,), np.uint32))
  shardings = state_shardings(abstract, mesh)
  rep = replicated(mesh)
  # The minibatch [G, B, ...] stays split along B, as the rings it is drawn from are.
  trainer.batch_sharding = NamedSharding(mesh, P(None, AXIS))
  opts = trainer.compiler_options  # TrainConfig.xla_options, as the unsharded jits have them
  trainer.init = jax.jit(trainer._init, out_shardings=shardings, compiler_options=opts)
  trainer.iteration = jax.jit(trainer._iteration, in_shardings=(shardings,),
                              out_shardings=(shardings, rep), donate_argnums=0, compiler_options=opts)
  trainer.mesh = mesh
  trainer.state_shardings = shardings
  return shardings


def put(tree, shardings):
  """Places a pytree (host values or arrays of any placement) with the given shardings.

  Leaves already placed so are kept; others are built from their host value with
  `jax.make_array_from_callback`, which works across processes (each fills its own devices;
  the value must be the same on every process, as restored checkpoint leaves are).
  """
  def one(x, s):
    if isinstance(x, jax.Array) and x.sharding.is_equivalent_to(s, x.ndim):
      return x
    host = np.asarray(x)
    return jax.make_array_from_callback(host.shape, s, lambda idx: host[idx])
  return jax.tree.map(one, tree, shardings)


# ----- host decisions across processes ------------------------------------------------------
def agree(flags: Dict[str, bool], any_of: Iterable[str] = ()) -> Dict[str, bool]:
  """Makes host-side decisions identical on every process (no-op with one process).

  Each flag takes process 0's value, except those in `any_of`, which are true if true on any
  process (e.g. a signal that reached only one host). Costs one tiny all-gather.
  """
  if jax.process_count() == 1:
    return dict(flags)
  from jax.experimental import multihost_utils
  keys = sorted(flags)
  local = np.asarray([bool(flags[k]) for k in keys], np.int32)
  every = np.asarray(multihost_utils.process_allgather(local)).reshape(jax.process_count(), len(keys))
  any_of = set(any_of)
  return {k: bool(every[:, i].any()) if k in any_of else bool(every[0, i]) for i, k in enumerate(keys)}


def describe(mesh: Mesh) -> str:
  d = mesh.devices.flat[0]
  kind = getattr(d, "device_kind", d.platform)
  procs = jax.process_count()
  return (f"{mesh.size} of {jax.device_count()} {kind} device(s)"
          + (f" over {procs} processes" if procs > 1 else ""))
