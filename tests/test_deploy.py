"""The deploy Controller (mjx_quad/deploy/controller.py) against the MJX env on one trajectory,
and in the loop a user ports to a robot: native MuJoCo (float64) read through MJCF sensors only,
with sensor noise and action latency, PD torques from the Controller's targets and gains.
Expected values come from the env itself, from MuJoCo's own quaternion functions and from
policy.json's documented formulas, never from the Controller alone."""
from __future__ import annotations

import collections
import json
import os
import shutil
import subprocess
import sys
import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_quad.config import EnvConfig
from mjx_quad.deploy import export
from mjx_quad.deploy.controller import Controller, ControllerError
from mjx_quad.sim import faults, robot
from mjx_quad.sim.env import QuadrupedEnv

sys.path.insert(0, os.path.dirname(__file__))
from eval_fixtures import random_controller  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FAULT = "FR_knee:free@0.1"
ONSET = 0.1
STEPS = 12
# an SDK that lists the legs FL, FR, RL, RR (ours: FR, FL, RR, RL)
SDK_JOINTS = tuple(f"{leg}_{k}" for leg in ("FL", "FR", "RL", "RR") for k in robot.JOINT_KINDS)
POLICY_IDX = np.array([SDK_JOINTS.index(n) for n in robot.JOINT_NAMES])  # x_policy = x_sdk[POLICY_IDX]
NOISE = {"joint_pos": 0.03, "joint_vel": 1.5, "gyro": 0.2, "quat_angle": 0.05}  # Playground's scale


@pytest.fixture(scope="module")
def env():
  return QuadrupedEnv(EnvConfig(obs="onboard", history=2, observe_fault=True, fault=FAULT))


@pytest.fixture(scope="module")
def policy_dir(env, tmp_path_factory):
  """A random-init MLP (D -> 64 -> 64 -> 12) with a non-trivial normaliser, via save_policy."""
  rng = np.random.default_rng(0)
  d = env.observation_size
  sizes = [d, 64, 64, 12]
  params = {"params": {f"Dense_{i}": {"kernel": rng.normal(0, 1 / np.sqrt(a), (a, b)).astype(np.float32),
                                      "bias": rng.normal(0, 0.1, b).astype(np.float32)}
                       for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:]))}}
  params["params"]["Dense_2"]["kernel"] *= 0.3  # moves around the standing pose
  stats = types.SimpleNamespace(mean=rng.normal(0, 0.2, d), var=rng.uniform(0.05, 2.0, d))
  path = str(tmp_path_factory.mktemp("deploy") / "onboard_policy")
  export.save_policy(path, params, env=env, obs_stats=stats)
  return path


@pytest.fixture(scope="module")
def env_rollout(env, policy_dir):
  """The env's own trajectory under the policy: states before each action, and the actions."""
  pol = export.load_policy(policy_dir)
  reset, step = jax.jit(env.reset), jax.jit(env.step)
  state = reset(jax.random.PRNGKey(3))
  rec = collections.defaultdict(list)
  for _ in range(STEPS):
    obs = np.asarray(state.obs)
    a = pol(obs)
    for k, v in (("qpos", state.pipeline_state.qpos), ("qvel", state.pipeline_state.qvel),
                 ("time", state.pipeline_state.time), ("obs", obs), ("action", a)):
      rec[k].append(np.asarray(v, np.float64))
    state = step(state, jnp.asarray(a))
  return {k: np.stack(v) for k, v in rec.items()}


def _flags(t: float, order=robot.JOINT_NAMES):
  """FR_knee free from t = ONSET (the onset is on the control grid: step 4)."""
  free = np.array([1.0 if (n == "FR_knee" and t >= ONSET - 1e-6) else 0.0 for n in order])
  return free, np.zeros(len(order))


def _gravity_mujoco(quat):
  """R(q)^T (0, 0, -1) by MuJoCo: rotate by the conjugate of the normalised quaternion."""
  q, qinv, g = np.asarray(quat, np.float64) / np.linalg.norm(quat), np.zeros(4), np.zeros(3)
  mujoco.mju_negQuat(qinv, q)
  mujoco.mju_rotVecQuat(g, np.array([0.0, 0.0, -1.0]), qinv)
  return g


# ----- import check ------------------------------------------------------------------------
def test_controller_imports_neither_jax_nor_mujoco_nor_the_simulator(policy_dir):
  code = ("import sys, numpy as np\n"
          "from mjx_quad.deploy.controller import Controller\n"
          f"c = Controller({policy_dir!r})\n"
          "c.step(quat=[1, 0, 0, 0], gyro=np.zeros(3), joint_pos=np.zeros(12), joint_vel=np.zeros(12))\n"
          "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'jaxlib', 'mujoco', 'flax', 'brax')"
          " or m.startswith('mjx_quad.sim'))\n"
          "print(bad)\n"
          "sys.exit(1 if bad else 0)\n")
  r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
  assert r.returncode == 0, r.stdout + r.stderr


# ----- the same trajectory as the env --------------------------------------------------------
def test_actions_equal_the_envs_on_its_trajectory(env, env_rollout, policy_dir):
  r, qadr, dadr = env_rollout, env.robot.qpos_adr, env.robot.dof_adr
  assert r["action"].std() > 0.05  # a policy that moves: the check is not on constant outputs
  c, c_sdk, c_grav = Controller(policy_dir), Controller(policy_dir, SDK_JOINTS), Controller(policy_dir)
  seen_fault = False
  for k in range(STEPS):
    qpos, qvel = r["qpos"][k], r["qvel"][k]
    free, locked = _flags(k * env.config.control_dt)
    seen_fault |= bool(free.any())
    cmd = c.step(quat=qpos[3:7], gyro=qvel[3:6], joint_pos=qpos[qadr], joint_vel=qvel[dadr],
                 fault_free=free, fault_locked=locked)
    np.testing.assert_allclose(c.obs, r["obs"][k], atol=1e-5, err_msg=f"observation at step {k}")
    np.testing.assert_allclose(cmd.action, r["action"][k], atol=1e-5, err_msg=f"action at step {k}")
    # the same readings in another SDK's joint order: the same actions, in that order
    inv = np.argsort(POLICY_IDX)  # x_sdk = x_policy[inv]
    f_sdk, l_sdk = _flags(k * env.config.control_dt, SDK_JOINTS)
    cmd2 = c_sdk.step(quat=qpos[3:7], gyro=qvel[3:6], joint_pos=qpos[qadr][inv], joint_vel=qvel[dadr][inv],
                      fault_free=f_sdk, fault_locked=l_sdk)
    np.testing.assert_allclose(cmd2.action, r["action"][k][inv], atol=1e-5)
    # projected gravity instead of the quaternion (computed by MuJoCo): the same actions
    cmd3 = c_grav.step(gravity=_gravity_mujoco(qpos[3:7]), gyro=qvel[3:6], joint_pos=qpos[qadr],
                       joint_vel=qvel[dadr], fault_free=free, fault_locked=locked)
    np.testing.assert_allclose(cmd3.action, r["action"][k], atol=1e-5)
  assert seen_fault and r["obs"][-1][c.terms["fault_free"]][robot.JOINT_NAMES.index("FR_knee")] == 1.0
  # a new episode starts from zero history and previous action, as the env's reset does
  c.reset()
  cmd = c.step(quat=r["qpos"][0][3:7], gyro=r["qvel"][0][3:6], joint_pos=r["qpos"][0][qadr],
               joint_vel=r["qvel"][0][dadr], fault_free=np.zeros(12), fault_locked=np.zeros(12))
  np.testing.assert_allclose(cmd.action, r["action"][0], atol=1e-5)


def test_policy_json_names_each_terms_sensor_and_old_policies_still_load(policy_dir, tmp_path):
  meta = json.load(open(os.path.join(policy_dir, "policy.json")))
  sensors = {t["name"]: t["sensor"] for t in meta["observation"]["terms"]}
  assert sensors["gravity"].startswith("framequat") and sensors["ang_vel"].startswith("gyro")
  assert sensors["joint_pos"].startswith("jointpos") and sensors["joint_vel"].startswith("jointvel")
  assert "detect" in sensors["fault_free"] and sensors["prev_action"] is None and sensors["history"] is None
  assert meta["observation"]["history"]["base_size"] == 3 + 3 + 12 * 3
  # a policy.json without the sensor keys (as written before them) runs the same
  old = str(tmp_path / "old")
  shutil.copytree(policy_dir, old)
  for t in meta["observation"]["terms"]:
    del t["sensor"]
  json.dump(meta, open(os.path.join(old, "policy.json"), "w"))
  rng = np.random.default_rng(5)
  a, b = Controller(policy_dir), Controller(old)
  for _ in range(3):
    x = dict(quat=[1.0, 0.0, 0.0, 0.0], gyro=rng.normal(size=3), joint_pos=rng.normal(size=12),
             joint_vel=rng.normal(size=12))
    np.testing.assert_array_equal(a.step(**x).action, b.step(**x).action)


# ----- the deploy loop: native MuJoCo through MJCF sensors ---------------------------------
def sensor_model() -> mujoco.MjModel:
  """The packaged robot with an IMU (framequat + gyro at the torso's `imu` site) and joint
  encoders (jointpos + jointvel) added to its MjSpec at load time; the XML file is untouched."""
  spec = mujoco.MjSpec.from_file(robot.DEFAULT_MODEL)
  site = mujoco.mjtObj.mjOBJ_SITE
  spec.add_sensor(name="imu_quat", type=mujoco.mjtSensor.mjSENS_FRAMEQUAT, objtype=site, objname="imu")
  spec.add_sensor(name="imu_gyro", type=mujoco.mjtSensor.mjSENS_GYRO, objtype=site, objname="imu")
  for j in SDK_JOINTS:
    for kind, typ in (("q", mujoco.mjtSensor.mjSENS_JOINTPOS), ("dq", mujoco.mjtSensor.mjSENS_JOINTVEL)):
      spec.add_sensor(name=f"{j}_{kind}", type=typ, objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=j)
  return spec.compile()


def read_sensors(m, d) -> dict:
  """What the robot's SDK reports: IMU quaternion and gyro, encoders in the SDK's joint order."""
  def s(name):
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
    return d.sensordata[m.sensor_adr[i]:m.sensor_adr[i] + m.sensor_dim[i]]
  return {"quat": s("imu_quat").copy(), "gyro": s("imu_gyro").copy(),
          "joint_pos": np.array([s(f"{j}_q")[0] for j in SDK_JOINTS]),
          "joint_vel": np.array([s(f"{j}_dq")[0] for j in SDK_JOINTS])}


def add_noise(rng, x: dict, level: float) -> dict:
  """Uniform sensor noise; the IMU's orientation turned by a random small rotation."""
  if level == 0:
    return x
  out = {k: x[k] + level * NOISE[k] * rng.uniform(-1, 1, x[k].shape) for k in ("gyro", "joint_pos", "joint_vel")}
  axis = rng.normal(size=3)
  dq, q = np.zeros(4), np.zeros(4)
  mujoco.mju_axisAngle2Quat(dq, axis / np.linalg.norm(axis), level * NOISE["quat_angle"] * rng.uniform(-1, 1))
  mujoco.mju_mulQuat(q, x["quat"], dq)
  out["quat"] = q
  return out


def deploy_loop(policy_dir, steps, noise=0.0, latency_substeps=0, seed=0):
  """The robot loop: every control step read the sensors, ask the Controller, and hand its
  command to the 'motor drivers', which run the PD law at every physics step; the command acts
  `latency_substeps` physics steps after its sensor reading. FR_knee breaks (free) at ONSET."""
  rng = np.random.default_rng(seed)
  m = sensor_model()
  d = mujoco.MjData(m)
  mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, robot.HOME_KEY))
  qadr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in SDK_JOINTS]
  d.qpos[qadr] += rng.uniform(-0.05, 0.05, 12)
  act = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, j) for j in SDK_JOINTS]
  broken = SDK_JOINTS.index("FR_knee")
  ctrl = Controller(policy_dir, joint_names=SDK_JOINTS)
  substeps = int(round(ctrl.control_dt / m.opt.timestep))
  meta = ctrl.policy.meta["action"]
  active, pending, rec = None, collections.deque(), []
  for k in range(steps):
    for i in range(substeps):
      mujoco.mj_step1(m, d)  # positions, velocities and the sensors of now
      s = read_sensors(m, d)
      if i == 0:
        x = add_noise(rng, s, noise)
        free, locked = ctrl.fault_flags({"FR_knee": "free"} if d.time >= ONSET - 1e-9 else {})
        cmd = ctrl.step(quat=x["quat"], gyro=x["gyro"], joint_pos=x["joint_pos"], joint_vel=x["joint_vel"],
                        fault_free=free, fault_locked=locked)
        rec.append(dict(x, qpos=d.qpos.copy(), qvel=d.qvel.copy(), time=d.time, cmd=cmd,
                        obs=ctrl.obs.copy(), free=free, locked=locked))
        pending.append((k * substeps + latency_substeps, cmd))
        if active is None:  # before the first command arrives: hold the standing pose
          active = cmd._replace(target=np.asarray(meta["home_joints"])[np.argsort(POLICY_IDX)])
      while pending and pending[0][0] <= k * substeps + i:
        active = pending.popleft()[1]
      tau = active.kp * (active.target - s["joint_pos"]) - active.kd * s["joint_vel"] + active.tau_ff
      tau = np.clip(tau, -active.torque_limit, active.torque_limit)
      if d.time >= ONSET - 1e-9:
        tau[broken] = 0.0  # the broken motor gives no torque
      d.ctrl[act] = tau
      mujoco.mj_step2(m, d)
  return rec


def test_deploy_loop_with_noise_and_latency_builds_the_documented_observation(policy_dir):
  meta = json.load(open(os.path.join(policy_dir, "policy.json")))
  act, terms = meta["action"], {t["name"]: t for t in meta["observation"]["terms"]}
  assert terms["joint_vel"]["scale"] == 0.1
  home, rng_rad = np.asarray(act["home_joints"]), act["target_range_rad"]
  inv = np.argsort(POLICY_IDX)
  rec = deploy_loop(policy_dir, steps=20, noise=1.0, latency_substeps=2, seed=1)
  hist, prev = [np.zeros(42), np.zeros(42)], np.zeros(12)
  for k, r in enumerate(rec):
    # the sensors are the state: the IMU frame is the torso's (up to the quaternion's sign)
    sign = np.sign(r["quat"] @ r["qpos"][3:7])
    g = _gravity_mujoco(r["quat"])
    base = np.concatenate([g, r["gyro"], r["joint_pos"][POLICY_IDX] - home,
                           0.1 * r["joint_vel"][POLICY_IDX], prev])
    want = np.concatenate([base, r["free"][POLICY_IDX], r["locked"][POLICY_IDX]] + hist)
    np.testing.assert_allclose(r["obs"], want, atol=1e-9, err_msg=f"observation at step {k}")
    assert sign != 0 and abs(np.linalg.norm(g) - 1) < 1e-12
    hist, prev = [base, hist[0]], r["cmd"].action[POLICY_IDX]
    cmd = r["cmd"]
    np.testing.assert_allclose(cmd.target, (home + cmd.action[POLICY_IDX] * rng_rad)[inv], atol=1e-12)
    for name in ("kp", "kd", "torque_limit"):
      np.testing.assert_array_equal(getattr(cmd, name), np.full(12, act[name]))
    assert np.all(cmd.tau_ff == 0) and np.all(np.abs(cmd.action) <= 1)
  assert rec[0]["obs"][2] < -0.95  # standing: gravity points down the torso's -z
  assert rec[-1]["free"][SDK_JOINTS.index("FR_knee")] == 1 and rec[3]["free"].sum() == 0


def test_deploy_loop_without_noise_sees_what_the_env_sees(env, policy_dir):
  """Native states (float64) through MJCF sensors: the Controller's observation equals the env's
  own observation function on the same state, time and fault, its history built by the env's
  observations of the states before."""
  rec = deploy_loop(policy_dir, steps=10, noise=0.0, latency_substeps=0, seed=2)
  fault = faults.parse(FAULT)
  data0 = env._data0
  def obs_fn(qpos, qvel, t, prev, hist):
    data = data0.replace(qpos=qpos, qvel=qvel, time=t)
    return env._obs(data, env._measure(data), prev, fault, hist)
  obs_fn = jax.jit(obs_fn)
  pol = export.load_policy(policy_dir)
  hist, prev = np.zeros((2, 42), np.float32), np.zeros(12, np.float32)
  for k, r in enumerate(rec):
    want = np.asarray(obs_fn(jnp.asarray(r["qpos"], jnp.float32), jnp.asarray(r["qvel"], jnp.float32),
                             jnp.float32(r["time"]), jnp.asarray(prev), jnp.asarray(hist)))
    np.testing.assert_allclose(r["obs"], want, atol=1e-5, err_msg=f"observation at step {k}")
    np.testing.assert_allclose(r["cmd"].action[POLICY_IDX], pol(want), atol=1e-5)
    # the IMU's quaternion is the torso's orientation qpos[3:7]
    np.testing.assert_allclose(np.abs(r["quat"] @ r["qpos"][3:7]), 1.0, atol=1e-12)
    hist, prev = np.stack([want[:42], hist[0]]), pol(want)
  assert any(r["free"].any() for r in rec)


def test_a_body_velocity_policy_without_fault_flags(tmp_path):
  """observe_body_vel on, observe_fault off, history 1: the estimator's velocity is the term
  lin_vel_body, in the history too; fault flags are refused, a missing velocity too."""
  cfg = EnvConfig(obs="onboard", history=1, observe_fault=False, observe_body_vel=True)
  env = QuadrupedEnv(cfg)
  rng = np.random.default_rng(4)
  d = env.observation_size
  assert d == 2 * 45
  c = random_controller(env, str(tmp_path / "body_vel"), rng, 32)
  qadr, dadr = env.robot.qpos_adr, env.robot.dof_adr
  prev_base = np.zeros(45)
  for k in range(3):
    qpos, qvel = np.asarray(env.robot.home_qpos, np.float64).copy(), rng.normal(0, 0.5, 18)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[qadr] += rng.normal(0, 0.2, 12)
    v_body, qinv = np.zeros(3), np.zeros(4)
    mujoco.mju_negQuat(qinv, qpos[3:7])
    mujoco.mju_rotVecQuat(v_body, qvel[0:3], qinv)  # a perfect estimator: R^T v
    prev = c.prev_action.copy()
    c.step(quat=qpos[3:7], gyro=qvel[3:6], joint_pos=qpos[qadr], joint_vel=qvel[dadr], body_vel=v_body)
    base = np.concatenate([_gravity_mujoco(qpos[3:7]), qvel[3:6], qpos[qadr] - env.robot.home_joints,
                           0.1 * qvel[dadr], prev, v_body])
    np.testing.assert_allclose(c.obs, np.concatenate([base, prev_base]), atol=1e-12)
    assert c.obs[c.terms["lin_vel_body"]].tolist() == v_body.tolist()
    prev_base = base
  with pytest.raises(ControllerError, match="pass body_vel"):
    c.step(**GOOD)
  with pytest.raises(ControllerError, match="does not observe fault flags"):
    c.step(**GOOD, body_vel=np.zeros(3), fault_free=np.zeros(12))


# ----- bad input: one-line errors -------------------------------------------------------------
GOOD = dict(quat=[1.0, 0.0, 0.0, 0.0], gyro=np.zeros(3), joint_pos=np.zeros(12), joint_vel=np.zeros(12))


@pytest.mark.parametrize("bad, match", [
    (dict(joint_pos=np.zeros(11)), r"joint_pos must have 12 values, got shape \(11,\)"),
    (dict(joint_vel=np.zeros((12, 1))), r"joint_vel must have 12 values"),
    (dict(gyro=[0.0, 0.0]), r"gyro must have 3 values"),
    (dict(quat=[1.0, 0.0, 0.0]), r"quat must have 4 values"),
    (dict(joint_pos=np.r_[np.zeros(4), np.nan, np.zeros(7)]), r"joint_pos is not finite at FR_hip: \[nan\]"),
    (dict(joint_vel=np.r_[np.inf, np.zeros(11)]), r"joint_vel is not finite at FL_abd"),
    (dict(gyro=[0.0, np.nan, 0.0]), r"gyro is not finite at 1"),
    (dict(quat=[np.nan, 0.0, 0.0, 1.0]), r"quat is not finite"),
    (dict(quat=[0.0, 0.0, 0.0, 0.0]), r"quat must be a unit quaternion"),
    (dict(quat=None, gravity=[0.0, 0.0, -9.81]), r"gravity must be the unit vector"),
    (dict(gravity=[0.0, 0.0, -1.0]), r"exactly one of quat .* and gravity"),
    (dict(quat=None), r"exactly one of quat"),
    (dict(joint_pos="FR_abd"), r"joint_pos must be numbers"),
    (dict(fault_free=np.zeros(3)), r"fault_free must have 12 values"),
    (dict(fault_locked=np.full(12, 2.0)), r"fault_locked must be flags in \[0, 1\]"),
    (dict(fault_free=np.ones(12), fault_locked=np.ones(12)), r"flagged both free and locked"),
    (dict(body_vel=np.zeros(3)), r"does not observe the body velocity"),
])
def test_bad_readings_give_one_line_errors(policy_dir, bad, match):
  c = Controller(policy_dir, SDK_JOINTS)
  with pytest.raises(ControllerError, match=match) as e:
    c.step(**dict(GOOD, **bad))
  assert "\n" not in str(e.value)
  # a refused reading changes nothing: the next good step is a fresh controller's first
  np.testing.assert_array_equal(c.step(**GOOD).action, Controller(policy_dir, SDK_JOINTS).step(**GOOD).action)


def _with_terms(src, dst, edit):
  shutil.copytree(src, dst)
  p = os.path.join(dst, "policy.json")
  meta = json.load(open(p))
  edit(meta)
  json.dump(meta, open(p, "w"))
  return dst


@pytest.mark.parametrize("names, match", [
    (SDK_JOINTS[:11], r"missing \['RR_knee'\]"),
    (SDK_JOINTS[:11] + ("RR_shin",), r"missing \['RR_knee'\], unknown \['RR_shin'\]"),
    (SDK_JOINTS[:11] + ("FL_abd",), r"joint_names repeats FL_abd"),
    ("FR_abd", r"a sequence of joint names"),
])
def test_joint_names_unlike_policy_json_are_refused(policy_dir, names, match):
  with pytest.raises(ControllerError, match=match) as e:
    Controller(policy_dir, names)
  assert "\n" not in str(e.value)


def test_the_robot_models_own_joint_names_map_like_policy_jsons(policy_dir, tmp_path):
  """A robot spec's policy (e.g. a Menagerie Go2's) records the model's joint names: an SDK
  may give those, in its own order."""
  model = tuple(f"{n}_joint" for n in robot.JOINT_NAMES)
  other = _with_terms(policy_dir, str(tmp_path / "model_names"),
                      lambda m: m["robot"].update(model_joints=list(model)))
  sdk_model = tuple(model[robot.JOINT_NAMES.index(n)] for n in SDK_JOINTS)
  a, b = Controller(policy_dir, SDK_JOINTS), Controller(other, sdk_model)
  assert b.joint_names == sdk_model
  rng = np.random.default_rng(7)
  x = dict(GOOD, joint_pos=rng.normal(size=12), joint_vel=rng.normal(size=12))
  np.testing.assert_array_equal(a.step(**x).target, b.step(**x).target)
  np.testing.assert_array_equal(b.fault_flags({sdk_model[4]: "locked"})[1], np.eye(12)[4])
  with pytest.raises(ControllerError, match=r"unknown joint 'FR_shin'"):
    b.fault_flags({"FR_shin": "free"})


def test_policies_that_need_privileged_terms_are_refused(policy_dir, tmp_path):
  shipped = os.path.join(REPO, "policies", "fr_knee_free")  # the seed's privileged observation
  with pytest.raises(ControllerError, match=r"term 'height' \(qpos\[2\]\) has no onboard sensor") as e:
    Controller(shipped)
  assert "\n" not in str(e.value)
  lateral = _with_terms(shipped, str(tmp_path / "lateral"),
                        lambda m: m["observation"]["terms"].pop(0))
  with pytest.raises(ControllerError, match=r"term 'lateral' \(qpos\[1\]\) has no onboard sensor"):
    Controller(lateral)
  body = _with_terms(policy_dir, str(tmp_path / "wrong_size"),
                     lambda m: m["observation"]["terms"][1].update(size=4))
  with pytest.raises(ControllerError, match=r"'ang_vel' has size 4, expected 3"):
    Controller(body)
  with pytest.raises(ControllerError, match=r"policy directory not found"):
    Controller(str(tmp_path / "nowhere"))


def test_a_heading_policy_zeroes_the_yaw_at_its_first_reading(tmp_path):
  """observe_heading: the term is (cos, sin) of the IMU's yaw minus the yaw of the first reading
  after reset(), by hand from the quaternion's ZYX yaw; a gravity reading alone is refused."""
  cfg = EnvConfig(obs="onboard", history=0, observe_fault=True, observe_heading=True)
  env = QuadrupedEnv(cfg)
  names = [t[0] for t in env.obs_layout()]
  assert names[names.index("prev_action") + 1] == "heading" and env.observation_size == 42 + 2 + 24
  rng = np.random.default_rng(5)
  c = random_controller(env, str(tmp_path / "heading"), rng, 16)

  def quat_of(yaw, pitch=0.0):  # (w, x, y, z) of Rz(yaw) Ry(pitch)
    return np.array([np.cos(yaw / 2) * np.cos(pitch / 2), -np.sin(yaw / 2) * np.sin(pitch / 2),
                     np.cos(yaw / 2) * np.sin(pitch / 2), np.sin(yaw / 2) * np.cos(pitch / 2)])

  x = dict(gyro=np.zeros(3), joint_pos=env.robot.home_joints, joint_vel=np.zeros(12))
  for yaw, pitch, want in ((0.7, 0.1, 0.0), (1.0, 0.2, 0.3), (0.7 - 0.5, 0.0, -0.5), (np.pi - 0.1, 0.0, np.pi - 0.8)):
    c.step(quat=quat_of(yaw, pitch), **x)
    np.testing.assert_allclose(c.term("heading"), [np.cos(want), np.sin(want)], atol=1e-9)
  c.reset()
  c.step(quat=quat_of(-2.0), **x)
  np.testing.assert_allclose(c.term("heading"), [1.0, 0.0], atol=1e-12)
  # a refused first step (its fault flags contradict each other, found after the heading is built)
  # sets no zero: the first accepted one does
  c.reset()
  both = np.eye(12)[0]
  with pytest.raises(ControllerError, match="flagged both free and locked"):
    c.step(quat=quat_of(1.0), fault_free=both, fault_locked=both, **x)
  c.step(quat=quat_of(0.0), **x)
  np.testing.assert_allclose(c.term("heading"), [1.0, 0.0], atol=1e-12)
  with pytest.raises(ControllerError, match="observes the heading"):
    c.step(gravity=[0.0, 0.0, -1.0], **x)
