"""The learner's configuration: `TD3Config` (the agent: networks, optimiser, exploration) and
`TrainConfig` (the training loop: robots, budgets, evals, checkpoints, stopping).

Beside `config.py`, which re-exports both (callers import them from `mjx_quad.config`); frozen
like every config dataclass, so each can be a static argument of `jax.jit`.
"""
from __future__ import annotations

import dataclasses
from typing import Optional, Tuple

from mjx_quad import xla_options


@dataclasses.dataclass(frozen=True)
class TD3Config:
  """TD3 as the seed describes it (Table 1 defaults), plus FastTD3 options.

  exploration: 'ou' (the seed's Ornstein-Uhlenbeck, per robot), 'gaussian',
    or 'mixed' (per-robot sigma drawn log-uniform in [sigma_min, sigma_max]).
  critic_layer_norm: LayerNorm after each hidden Dense of the critics.
  compute_dtype: 'float32' or 'bfloat16': the networks' matmul dtype (parameters, optimiser
    states and targets stay float32).
  actor_avg: policy averaging: > 0 keeps an EMA of the actor's parameters with this rate per
    actor step, and that average is the policy evaluated and exported (0: the online actor).
  n_step: critic targets from n-step returns (1 = TD3's one-step target), cut at episode ends;
    sampled from the same replay ring (`replay.sample_nstep`).
  The scalar fields (learning rates, gamma, tau, noise scales) are the defaults
  of `mjx_quad.agent.hparams.HParams`, which a population varies per learner.
  """
  actor_lr: float = 4e-4
  critic_lr: float = 2e-3
  gamma: float = 0.99
  tau: float = 0.001
  policy_delay: int = 2
  target_noise: float = 0.2
  target_noise_clip: float = 0.5
  actor_hidden: Tuple[int, ...] = (256, 256)
  critic_hidden: Tuple[int, ...] = (256, 256)
  max_grad_norm: Optional[float] = None
  critic_layer_norm: bool = False
  compute_dtype: str = "float32"
  exploration: str = "ou"
  expl_sigma: float = 0.2
  ou_theta: float = 0.15
  sigma_min: float = 0.05
  sigma_max: float = 0.5
  actor_avg: float = 0.0
  n_step: int = 1

  def __post_init__(self):
    if self.exploration not in ("ou", "gaussian", "mixed"):
      raise ValueError(f"TD3Config.exploration must be 'ou', 'gaussian' or 'mixed', got {self.exploration!r}")
    if self.compute_dtype not in ("float32", "bfloat16"):
      raise ValueError(f"TD3Config.compute_dtype must be 'float32' or 'bfloat16', got {self.compute_dtype!r}")
    if self.policy_delay < 1:
      raise ValueError(f"TD3Config.policy_delay must be >= 1, got {self.policy_delay!r}")
    if not 0.0 < self.tau <= 1.0:
      raise ValueError(f"TD3Config.tau must be in (0, 1], got {self.tau!r}")
    if not 0.0 <= self.actor_avg < 1.0:
      raise ValueError(f"TD3Config.actor_avg must be in [0, 1), got {self.actor_avg!r}")
    if isinstance(self.n_step, bool) or not isinstance(self.n_step, int) or self.n_step < 1:
      raise ValueError(f"TD3Config.n_step must be an integer >= 1, got {self.n_step!r}")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """The training loop.

  num_envs: robots stepped in lockstep.
  env_steps_per_iter: K, control steps of all robots per jitted iteration.
  updates_per_iter: G, gradient updates per jitted iteration.
  batch_size: minibatch size B of each update.
  buffer_size: replay capacity in transitions.
  warmup_steps: env steps (summed over robots) with uniform random actions.
  total_steps: env-step budget summed over robots (0 = from max_episodes).
  max_episodes: the seed's cap, counted as a step budget max_episodes * 400.
  target_return: with stop_on='return': stop when the mean of the last 100
    episode returns reaches it (None = the reward variant's documented default).
  normalize_obs: running mean/var observation normalisation.
  stop_on: 'gait' (stop when the gait eval's success rate is >= gait_success
    on every eval case in gait_consecutive evals in a row), 'return', or 'none'
    (budget / time only).
  eval_every_s: seconds between gait evals (deterministic policy, own robots).
  eval_every_steps: env steps per learner between gait evals instead (0 = by eval_every_s): an eval
    after each iteration that crosses a multiple of it, so evals land at the same training
    progress whatever the machine or the population size (recipe grids, sample efficiency).
  eval_episodes: random starts per eval case.
  max_time_s: wall-clock cap of the run in seconds (None = none).
  fault_balance: balanced sampling of a 'random' fault run, B in [0, 1] (fault_mix.py; 0 = off).
  curriculum: a 'random' fault run's fault share and onset range grow with the eval success.
  eval_compile_ahead: 'auto' | 'on' | 'off': compile the gait eval in a thread beside the first
    iteration's compile (runs bounded by time alone; see runner.py). 'auto' = on except on the CPU
    backend, where the two compiles share the cores and the first eval came 22-30 s later than
    compiled lazily (2-core CPU, CPU default, 2 A/B pairs).
  xla_options: XLA compile options of the trainer's own jits ('name=value', e.g.
    'xla_gpu_enable_triton_gemm=false'; mjx_quad/xla_options.py), where XLA_FLAGS would set them
    for every function of the process. () = XLA's defaults.
  split_iteration: the iteration as two jits, `collect` (the K env steps) and `learn` (the G
    updates), called one after the other, which `Trainer.compile_iteration` compiles side by side
    in two threads (a GPU host's spare cores; one device only). The same computation as the one jit.
  max_restores: K of the divergence guard (mjx_quad/train/guard.py): an iteration whose updates
    give a non-finite critic/actor loss or parameter is dropped and the learner goes on from its
    last finite state; after K such restores in a row a learner has diverged, and the run stops
    once every learner has (one learner: at once), with a message and exit status 1.
  A run also stops at the step budget (total_steps, else max_episodes x 400;
  both 0 = no step budget).
  """
  num_envs: int = 2048
  env_steps_per_iter: int = 8
  updates_per_iter: int = 8
  batch_size: int = 8192
  buffer_size: int = 1_000_000
  warmup_steps: int = 100_000
  total_steps: int = 0
  max_episodes: int = 20_000
  target_return: Optional[float] = None
  normalize_obs: bool = True
  seed: int = 0
  log_every_s: float = 10.0
  checkpoint_every_s: float = 120.0
  keep_checkpoints: int = 3
  save_buffer: bool = False
  stop_on: str = "gait"
  eval_every_s: float = 20.0
  eval_every_steps: int = 0
  eval_episodes: int = 16
  gait_success: float = 0.95
  gait_consecutive: int = 2
  max_time_s: Optional[float] = None
  fault_balance: float = 0.0
  curriculum: bool = False
  eval_compile_ahead: str = "auto"
  xla_options: Tuple[str, ...] = ()
  split_iteration: bool = False
  max_restores: int = 5

  def __post_init__(self):
    xla_options.parse(self.xla_options)  # the form; XLA checks names and values (Trainer)
    object.__setattr__(self, "xla_options", tuple(self.xla_options))  # a list too: hashable
    if self.eval_compile_ahead not in ("auto", "on", "off"):
      raise ValueError(f"TrainConfig.eval_compile_ahead must be 'auto', 'on' or 'off', got {self.eval_compile_ahead!r}")
    if not 0.0 <= self.fault_balance <= 1.0:
      raise ValueError(f"TrainConfig.fault_balance must be in [0, 1], got {self.fault_balance!r}")
    if self.stop_on not in ("gait", "return", "none"):
      raise ValueError(f"TrainConfig.stop_on must be 'gait', 'return' or 'none', got {self.stop_on!r}")
    for name in ("eval_episodes", "gait_consecutive", "max_restores"):
      v = getattr(self, name)
      if not isinstance(v, int) or v <= 0:
        raise ValueError(f"TrainConfig.{name} must be a positive integer, got {v!r}")
    if not self.eval_every_s > 0:
      raise ValueError(f"TrainConfig.eval_every_s must be > 0, got {self.eval_every_s!r}")
    if not 0.0 < self.gait_success <= 1.0:
      raise ValueError(f"TrainConfig.gait_success must be in (0, 1], got {self.gait_success!r}")
    if self.max_time_s is not None and not self.max_time_s > 0:
      raise ValueError(f"TrainConfig.max_time_s must be > 0, got {self.max_time_s!r}")
    for name in ("num_envs", "env_steps_per_iter", "updates_per_iter", "batch_size", "buffer_size"):
      v = getattr(self, name)
      if not isinstance(v, int) or v <= 0:
        raise ValueError(f"TrainConfig.{name} must be a positive integer, got {v!r}")
    for name in ("warmup_steps", "total_steps", "max_episodes", "eval_every_steps"):
      v = getattr(self, name)
      if not isinstance(v, int) or v < 0:
        raise ValueError(f"TrainConfig.{name} must be a non-negative integer, got {v!r}")
