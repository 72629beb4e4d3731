"""Joint faults: the spec grammar, the random sampler, and their physics in MJX
(free swing, locking, passive damping, per-robot faults in one batch)."""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_quad.sim import faults, robot
from mjx_quad.config import EnvConfig, FaultConfig
from mjx_quad.sim.env import QuadrupedEnv

# joint indices written out by hand from the JOINT_NAMES order FR FL RR RL x abd hip knee
FR_ABD, FR_HIP, FR_KNEE = 0, 1, 2
RL_HIP, RL_KNEE = 10, 11
# observation offsets: height 1, lateral 1, quat 4, lin_vel 3, ang_vel 3, joint_pos 12,
# joint_vel 12, prev_action 12 -> fault_free at 48, fault_locked at 60
OBS_FREE, OBS_LOCKED = 48, 60
DT = 0.025  # control period


def _state_np(fs: faults.FaultState):
  return {k: np.asarray(getattr(fs, k)) for k in ("free", "locked", "onset_s", "lock_angle")}


# ============================================================================
# grammar: parse_spec / parse
# ============================================================================
@pytest.mark.parametrize("text", ["none", "", "  none ", "healthy"])
def test_parse_spec_none(text):
  fs = faults.parse_spec(text)
  assert fs.text == "none" and fs.entries == () and not fs.random and fs.deterministic
  st = _state_np(faults.parse(text))
  assert not st["free"].any() and not st["locked"].any()
  assert np.all(np.isinf(st["onset_s"]))


def test_parse_spec_random():
  fs = faults.parse_spec("random")
  assert fs.random and fs.entries == () and not fs.deterministic
  with pytest.raises(ValueError, match="random"):
    faults.parse("random")


@pytest.mark.parametrize("text,joint,kind,lo,hi,angle", [
    ("FR_knee:free", FR_KNEE, "free", 0.0, 0.0, None),
    ("FR_knee:free@0.2", FR_KNEE, "free", 0.2, 0.2, None),
    ("FR_knee:free@0..3", FR_KNEE, "free", 0.0, 3.0, None),
    ("FR_knee:free@1..2", FR_KNEE, "free", 1.0, 2.0, None),
    ("RL_hip:locked@1.5", RL_HIP, "locked", 1.5, 1.5, None),
    ("RL_hip:locked=0.6@1.5", RL_HIP, "locked", 1.5, 1.5, 0.6),
    ("RL_hip:locked=-0.1", RL_HIP, "locked", 0.0, 0.0, -0.1),
    ("FR_abd:locked", FR_ABD, "locked", 0.0, 0.0, None),
])
def test_parse_spec_single_entry(text, joint, kind, lo, hi, angle):
  fs = faults.parse_spec(text)
  assert not fs.random
  assert fs.entries == (faults.FaultEntry(joint=joint, kind=kind, onset_lo=lo, onset_hi=hi, angle=angle),)
  assert fs.deterministic == (lo == hi)


def test_parse_spec_several():
  fs = faults.parse_spec("FR_knee:locked@1.5,RL_hip:free")
  assert fs.entries == (
      faults.FaultEntry(joint=FR_KNEE, kind="locked", onset_lo=1.5, onset_hi=1.5),
      faults.FaultEntry(joint=RL_HIP, kind="free", onset_lo=0.0, onset_hi=0.0))
  # whitespace around entries is allowed
  assert faults.parse_spec(" FR_knee:locked@1.5 , RL_hip:free ").entries == fs.entries


def test_parse_states_by_hand():
  st = _state_np(faults.parse("FR_knee:free@0.2"))
  exp_free = np.zeros(12, bool)
  exp_free[FR_KNEE] = True
  np.testing.assert_array_equal(st["free"], exp_free)
  assert not st["locked"].any()
  assert st["onset_s"][FR_KNEE] == pytest.approx(0.2)
  assert np.all(np.isinf(np.delete(st["onset_s"], FR_KNEE)))
  assert np.all(np.isnan(st["lock_angle"]))

  st = _state_np(faults.parse("RL_hip:locked=0.6@1.5,FR_knee:free"))
  assert st["locked"].tolist() == [j == RL_HIP for j in range(12)]
  assert st["free"].tolist() == [j == FR_KNEE for j in range(12)]
  assert st["onset_s"][RL_HIP] == pytest.approx(1.5) and st["onset_s"][FR_KNEE] == 0.0
  assert st["lock_angle"][RL_HIP] == pytest.approx(0.6)
  assert np.isnan(np.delete(st["lock_angle"], RL_HIP)).all()

  st = _state_np(faults.parse("RL_hip:locked@1.5"))
  assert np.isnan(st["lock_angle"][RL_HIP])  # NaN = "its angle at onset"

  for spec in ("FR_knee:free@0..3", "FR_knee:free@1..2"):
    with pytest.raises(ValueError, match="distribution"):
      faults.parse(spec)


@pytest.mark.parametrize("spec", ["FR_knee:free@0.2", "RL_hip:locked=0.6@1.5", "FR_knee:locked@1.5,RL_hip:free",
                                  "none", "FR_abd:free"])
def test_describe_roundtrip(spec):
  text = faults.describe(faults.parse(spec))
  a, b = _state_np(faults.parse(text)), _state_np(faults.parse(spec))
  for k in a:
    np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.parametrize("spec,bad", [
    ("XX_knee:free", "XX_knee"),
    ("FR_knee:broken", "broken"),
    ("FR_knee:free@-1", "-1"),
    ("FR_knee", "FR_knee"),
    ("FR_knee:free@", "FR_knee:free@"),
    ("FR_knee:free@2..1", "2..1"),
    ("FR_knee:free=0.3", "FR_knee:free=0.3"),  # only a locked fault takes an angle
    ("FR_knee:free,FR_knee:locked", "FR_knee"),  # a joint twice
    ("FR_knee:free,", "FR_knee:free,"),
])
def test_bad_specs_raise_naming_the_value(spec, bad):
  with pytest.raises(ValueError) as ei:
    faults.parse_spec(spec)
  assert bad in str(ei.value)


def test_non_string_spec_raises():
  with pytest.raises(ValueError):
    faults.parse_spec(3)


def test_env_rejects_bad_fault_spec():
  with pytest.raises(ValueError, match="XX_knee"):
    QuadrupedEnv(EnvConfig(fault="XX_knee:free"))


@pytest.mark.parametrize("kwargs", [
    dict(healthy_prob=1.5), dict(locked_prob=-0.1), dict(onset_range_s=(-1.0, 0.0)),
    dict(onset_range_s=(2.0, 1.0)), dict(max_joints=0), dict(max_joints=5), dict(max_joints=13),
])
def test_fault_config_validation(kwargs):
  with pytest.raises(ValueError):
    FaultConfig(**kwargs)


# ============================================================================
# samplers
# ============================================================================
def _draw(spec, cfg, n, seed=0):
  keys = jax.random.split(jax.random.PRNGKey(seed), n)
  fs = jax.jit(jax.vmap(lambda k: faults.sample(spec, cfg, k)))(keys)
  return _state_np(fs)


def test_sample_random_respects_fault_config():
  n = 4000
  cfg = FaultConfig(healthy_prob=0.3, locked_prob=0.25, onset_range_s=(0.5, 1.5), max_joints=3)
  st = _draw(faults.parse_spec("random"), cfg, n)
  failed = st["free"] | st["locked"]
  assert not (st["free"] & st["locked"]).any()  # never both on one joint
  count = failed.sum(1)
  healthy = count == 0
  # healthy share ~ healthy_prob (4 sigma of a binomial share)
  sig = math.sqrt(0.3 * 0.7 / n)
  assert abs(healthy.mean() - 0.3) < 4 * sig
  # failed robots lose 1..max_joints joints, each count about equally often
  assert count.max() <= 3
  frac = np.array([(count == c).sum() for c in (1, 2, 3)]) / (~healthy).sum()
  np.testing.assert_allclose(frac, 1 / 3, atol=0.05)
  # onsets in range where failed, inf elsewhere; spread over the range
  on = st["onset_s"][failed]
  assert on.min() >= 0.5 and on.max() <= 1.5
  assert on.min() < 0.55 and on.max() > 1.45
  assert np.all(np.isinf(st["onset_s"][~failed]))
  # locked share of failed joints ~ locked_prob
  m = failed.sum()
  assert abs(st["locked"].sum() / m - 0.25) < 4 * math.sqrt(0.25 * 0.75 / m)
  assert np.all(np.isnan(st["lock_angle"]))
  # every joint gets picked (all 12 eligible by default)
  assert np.all(failed.sum(0) > 0)


def test_sample_random_eligible_joints_and_cap():
  cfg = FaultConfig(healthy_prob=0.0, max_joints=4, joints=("FR_knee", "RL_hip"))
  st = _draw(faults.parse_spec("random"), cfg, 500, seed=1)
  failed = st["free"] | st["locked"]
  allowed = np.zeros(12, bool)
  allowed[[FR_KNEE, RL_HIP]] = True
  assert not failed[:, ~allowed].any()
  count = failed.sum(1)
  assert count.min() == 1 and count.max() == 2  # capped by the 2 eligible joints
  np.testing.assert_array_equal(st["onset_s"][failed], 0.0)  # default onset range (0, 0)


def test_sample_random_extremes():
  st = _draw(faults.parse_spec("random"), FaultConfig(healthy_prob=1.0), 200)
  assert not (st["free"] | st["locked"]).any()
  st = _draw(faults.parse_spec("random"), FaultConfig(healthy_prob=0.0, locked_prob=1.0, max_joints=4), 200)
  assert st["locked"].any(1).all() and not st["free"].any()


def test_sample_onset_range_spec():
  st = _draw(faults.parse_spec("FR_knee:free@1..2"), FaultConfig(), 1000)
  assert st["free"][:, FR_KNEE].all() and st["free"].sum() == 1000 and not st["locked"].any()
  on = st["onset_s"][:, FR_KNEE]
  assert on.min() >= 1.0 and on.max() <= 2.0
  assert on.min() < 1.05 and on.max() > 1.95 and abs(on.mean() - 1.5) < 0.05
  assert np.all(np.isinf(np.delete(st["onset_s"], FR_KNEE, axis=1)))


def test_sample_deterministic_spec_equals_parse():
  spec = "RL_hip:locked=0.6@0.5,FR_knee:free@0.2"
  st = _draw(faults.parse_spec(spec), FaultConfig(), 3)
  ref = _state_np(faults.parse(spec))
  for k in ref:
    for b in range(3):
      np.testing.assert_array_equal(st[k][b], ref[k])


def test_env_random_spec_draws_per_robot_faults(env_random, jit_reset_random):
  assert env_random.config.fault_sampler.healthy_prob == 0.25
  s = jit_reset_random(jax.random.split(jax.random.PRNGKey(0), 256))
  st = _state_np(s.info["fault"])
  failed = st["free"] | st["locked"]
  assert abs((failed.sum(1) == 0).mean() - 0.25) < 4 * math.sqrt(0.25 * 0.75 / 256)
  assert (failed.sum(1) <= 1).all()  # max_joints = 1 by default
  assert len({tuple(r) for r in failed.astype(int)}) > 10  # robots differ
  # onsets are 0 (default onset_range_s): the flags are on in the reset observation already
  obs = np.asarray(s.obs)
  np.testing.assert_array_equal(obs[:, OBS_FREE:OBS_LOCKED], st["free"].astype(np.float32))
  np.testing.assert_array_equal(obs[:, OBS_LOCKED:OBS_LOCKED + 12], st["locked"].astype(np.float32))


# ============================================================================
# masks (pure)
# ============================================================================
def test_active_and_mask_torque_onset_inclusive():
  f = faults.parse("FR_knee:free@0.2,RL_hip:locked@0.5")
  tau = jnp.arange(1.0, 13.0)
  for t, free_on, lock_on in [(0.0, False, False), (0.199, False, False), (0.2, True, False),
                              (0.3, True, False), (0.5, True, True), (5.0, True, True)]:
    fr, lk = faults.active(f, jnp.float32(t))
    assert bool(fr[FR_KNEE]) == free_on and bool(lk[RL_HIP]) == lock_on, t
    assert int(fr.sum()) == int(free_on) and int(lk.sum()) == int(lock_on)
    out = np.asarray(faults.mask_torque(tau, f, jnp.float32(t)))
    exp = np.arange(1.0, 13.0)
    if free_on:
      exp[FR_KNEE] = 0.0
    if lock_on:
      exp[RL_HIP] = 0.0
    np.testing.assert_array_equal(out, exp)


def test_env_torque_masked_at_onset_not_before(jit_torque, data_single):
  """env.torque on one robot's data: full PD torque just before 0.2 s, exactly 0 from 0.2 s."""
  f = faults.parse("FR_knee:free@0.2")
  a = jnp.full(12, 0.7)
  before = jit_torque(data_single.replace(time=jnp.float32(0.195)), a, f)
  at = jit_torque(data_single.replace(time=jnp.float32(0.2)), a, f)
  assert abs(float(before[FR_KNEE])) > 1.0
  assert float(at[FR_KNEE]) == 0.0
  np.testing.assert_array_equal(np.delete(np.asarray(at), FR_KNEE), np.delete(np.asarray(before), FR_KNEE))
  # the simulator's clock is a float32 sum of 5 ms timesteps: after 40 substeps it reads
  # 0.19999994 < float32(0.2), yet this is the substep at t = 0.2 s and the fault is on
  t40 = np.float32(0.0)
  for _ in range(40):
    t40 = np.float32(t40 + np.float32(0.005))
  assert t40 < np.float32(0.2)
  at40 = jit_torque(data_single.replace(time=jnp.float32(t40)), a, f)
  assert float(at40[FR_KNEE]) == 0.0


# ============================================================================
# physics of faults in MJX (shared compiled batch step)
# ============================================================================
def _dof(env, j):
  return int(env.robot.dof_adr[j])


def _qadr(env, j):
  return int(env.robot.qpos_adr[j])


def test_free_swing_zero_actuator_force_from_onset(env_none, jit_reset, jit_step, stack_faults,
                                                    random_actions, rollout, nbatch):
  specs = ["FR_knee:free@0.2", "none", "FR_knee:free", "RL_hip:locked@0.1"]
  assert len(specs) == nbatch
  s = jit_reset(jax.random.split(jax.random.PRNGKey(1), nbatch), stack_faults(specs))
  traj = rollout(jit_step, s, random_actions(0, 16))
  knee, hip = _dof(env_none, FR_KNEE), _dof(env_none, RL_HIP)
  for k, st in enumerate(traj, start=1):
    t_end = k * DT  # the step covered [t_end - 0.025, t_end); qfrc_actuator is of its last substep
    f = np.asarray(st.pipeline_state.qfrc_actuator)
    obs = np.asarray(st.obs)
    if t_end <= 0.2 + 1e-9:
      assert abs(f[0, knee]) > 1e-4, k
    else:
      assert f[0, knee] == 0.0, k
    # the fault flag observed at time t_end: on from 0.2 s (onset inclusive)
    assert obs[0, OBS_FREE + FR_KNEE] == (1.0 if t_end >= 0.2 - 1e-9 else 0.0), (k, t_end)
    assert abs(f[1, knee]) > 1e-4, k  # healthy robot: motor on
    assert f[2, knee] == 0.0 and obs[2, OBS_FREE + FR_KNEE] == 1.0  # free from t = 0
    if t_end <= 0.1 + 1e-9:
      assert abs(f[3, hip]) > 1e-4, k
    else:
      assert f[3, hip] == 0.0, k
    assert obs[3, OBS_LOCKED + RL_HIP] == (1.0 if t_end >= 0.1 - 1e-9 else 0.0), (k, t_end)
    # no other joint loses its motor
    others = np.delete(f[:, 6:], [FR_KNEE], axis=1)
    assert np.all(np.abs(others[:2]) > 0)


def test_locked_joint_holds_onset_angle_under_random_actions(env_none, jit_reset, jit_step, stack_faults,
                                                             random_actions, rollout, nbatch):
  specs = ["RL_hip:locked@0.1", "none", "FR_knee:locked", "RL_hip:locked=0.6@0.5"]
  s0 = jit_reset(jax.random.split(jax.random.PRNGKey(2), nbatch), stack_faults(specs))
  acts = random_actions(1, 80)  # 2 s
  acts[:, 3] = 0.0  # robot 3 holds the home pose: its hip moves only because of the lock
  traj = rollout(jit_step, s0, acts)
  q = np.array([np.asarray(st.pipeline_state.qpos) for st in traj])  # [80, B, nq]
  t = np.arange(1, 81) * DT
  hip, knee = _qadr(env_none, RL_HIP), _qadr(env_none, FR_KNEE)

  # robot 0: RL_hip locked at its angle at t = 0.1 s (end of step 4)
  q_on = q[3, 0, hip]
  assert abs(q_on - env_none.robot.home_joints[RL_HIP]) > np.deg2rad(2)  # it had moved before onset
  dev = np.abs(q[3:, 0, hip] - q_on)
  assert np.rad2deg(dev.max()) < 1.0
  # the healthy robot under the same kind of actions swings that joint far more than 1 degree
  assert np.rad2deg(np.abs(q[3:, 1, hip] - q[3, 1, hip]).max()) > 5.0
  # robot 2: FR_knee locked from t = 0 at its reset angle
  q_reset = float(s0.pipeline_state.qpos[2, knee])
  assert np.rad2deg(np.abs(q[:, 2, knee] - q_reset).max()) < 1.0
  # robot 3: locked at the given angle 0.6 from 0.5 s; before that the PD hold keeps ~0.9
  home = env_none.robot.home_joints[RL_HIP]
  assert np.all(np.abs(q[t < 0.5 - 1e-9, 3, hip] - home) < 0.05)
  late = t >= 0.75
  np.testing.assert_allclose(q[late, 3, hip], 0.6, atol=np.deg2rad(1.0))
  np.testing.assert_allclose(q[-1, 3, hip], 0.6, atol=2e-3)
  # the motor of a locked joint is off
  assert np.asarray(traj[-1].pipeline_state.qfrc_actuator)[0, _dof(env_none, RL_HIP)] == 0.0


def test_free_joint_keeps_passive_damping_and_swings_under_gravity(env_none, jit_reset, jit_step, stack_faults,
                                                                  rollout, nbatch):
  m = env_none.mj_model
  dof, qa = _dof(env_none, FR_KNEE), _qadr(env_none, FR_KNEE)
  damping = float(m.dof_damping[dof])
  assert damping == pytest.approx(0.3)
  h = m.opt.timestep
  specs = ["FR_knee:free", "none", "FR_knee:free", "none"]
  s0 = jit_reset(jax.random.split(jax.random.PRNGKey(3), nbatch), stack_faults(specs))
  traj = rollout(jit_step, s0, np.zeros((20, nbatch, 12), np.float32))  # PD hold elsewhere, 0.5 s
  q = np.array([np.asarray(st.pipeline_state.qpos[:, qa]) for st in traj])
  q0 = np.asarray(s0.pipeline_state.qpos[:, qa])
  # the free knee folds under the robot's weight; the held ones sag only a little
  assert abs(q[-1, 0] - q0[0]) > 0.3 and abs(q[-1, 2] - q0[2]) > 0.3
  assert abs(q[-1, 1] - q0[1]) < 0.1 and abs(q[-1, 3] - q0[3]) < 0.1
  # damping force -b * dq of the last substep: dq before it, by hand from the Euler
  # update dq_new = dq_old + h * qacc (eulerdamp is disabled in the MJCF)
  checked = 0
  for st in traj[:8]:
    d = st.pipeline_state
    dq_old = np.asarray(d.qvel[0, dof]) - h * np.asarray(d.qacc[0, dof])
    assert float(d.qfrc_actuator[0, dof]) == 0.0
    np.testing.assert_allclose(float(d.qfrc_passive[0, dof]), -damping * dq_old, rtol=1e-3, atol=1e-5)
    checked += abs(dq_old) > 0.1
  assert checked > 0  # the damping force was checked while the joint moved


@pytest.mark.slow  # own MJX compile (unbatched step, ~15-30 s)
def test_batch_of_different_faults_matches_each_robot_alone(env_none, jit_reset, jit_step, jit_reset_single,
                                                            jit_step_single, stack_faults, rollout, nbatch):
  rnd = faults.sample(faults.parse_spec("random"),
                      FaultConfig(healthy_prob=0.0, max_joints=3, onset_range_s=(0.0, 0.3)),
                      jax.random.PRNGKey(11))
  assert bool((rnd.free | rnd.locked).any())
  fl = [faults.parse("none"), faults.parse("FR_knee:free"), faults.parse("RL_hip:locked@0.1"), rnd]
  assert len(fl) == nbatch
  keys = jax.random.split(jax.random.PRNGKey(4), nbatch)
  K = 20
  t = np.arange(K)[:, None, None] * DT
  phase = np.arange(nbatch)[None, :, None] + np.arange(12)[None, None, :] / 12.0
  acts = (0.6 * np.sin(2 * np.pi * 2.0 * t + 2 * np.pi * phase)).astype(np.float32)  # [K, B, 12]
  batch = rollout(jit_step, jit_reset(keys, stack_faults(fl)), acts)[-1]
  for b in range(nbatch):
    alone = rollout(jit_step_single, jit_reset_single(keys[b], fl[b]), acts[:, b])[-1]
    np.testing.assert_allclose(np.asarray(alone.pipeline_state.qpos),
                               np.asarray(batch.pipeline_state.qpos[b]), atol=1e-5, err_msg=f"robot {b}")
    np.testing.assert_allclose(np.asarray(alone.obs), np.asarray(batch.obs[b]), atol=1e-4)
  # the faults did make the robots differ
  qb = np.asarray(batch.pipeline_state.qpos)
  assert np.abs(qb[1] - qb[0]).max() > 1e-2 and np.abs(qb[2] - qb[0]).max() > 1e-2
