<!--
  mjx_quad quadruped: a 12-DOF robot dog of the 10-15 kg class (Unitree A1/Go1-like proportions),
  written for this project. Whole world in one file: floor + robot.

  Joints per leg (FR FL RR RL): <leg>_abd (abduction/adduction, about x), <leg>_hip (about y),
  <leg>_knee (about y). Knees point backward (Go1 convention): positive hip swings the thigh back,
  negative knee folds the shank forward.

  One place for each number:
    * physics timestep, solver         -> <option> here
    * joint damping / armature / range -> <default class="joint"> and each joint here
    * actuator: pure torque motors (gear 1, ctrlrange = +-25 N*m, the seed's torque limit). The PD
      law and its gains live in mjx_quad.config.EnvConfig (computed in JAX every physics substep).
    * locking-fault brake: one joint equality per joint (inactive by default; the environment turns
      it on per robot at fault onset and sets the locked angle).
  Collisions, chosen for MJX speed: only the four foot spheres collide, and only with the floor
  (floor contype=1 conaffinity=0, feet contype=0 conaffinity=1). Falls are detected from the torso
  height and tilt, not from contacts.
-->
<mujoco model="mjx_quad">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" iterations="4" ls_iterations="8" integrator="Euler" solver="Newton" cone="pyramidal">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0" density="0" rgba="0.25 0.3 0.35 1"/>
    <default class="joint">
      <joint type="hinge" damping="0.3" armature="0.01" limited="true"/>
    </default>
    <default class="foot">
      <geom type="sphere" size="0.022" contype="0" conaffinity="1" condim="3" friction="0.9 0.02 0.01"
            priority="1" rgba="0.1 0.1 0.1 1"/>
    </default>
    <default class="lock">
      <equality active="false" solref="0.01 1" solimp="0.95 0.99 0.001"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.3 0.4 0.5" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="0" condim="3"/>
    <camera name="track" mode="trackcom" pos="0.6 -1.6 0.6" xyaxes="0.94 0.34 0 -0.12 0.33 0.94"/>

    <body name="torso" pos="0 0 0.30">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="6.0" diaginertia="0.030 0.110 0.125"/>
      <geom name="torso" type="box" size="0.19 0.07 0.055" rgba="0.85 0.55 0.15 1"/>
      <site name="imu" pos="0 0 0"/>

      <!-- Front right -->
      <body name="FR_hip" pos="0.19 -0.05 0">
        <inertial pos="0 -0.03 0" mass="0.7" diaginertia="0.0006 0.0009 0.0007"/>
        <joint name="FR_abd" class="joint" axis="1 0 0" range="-0.87 0.87"/>
        <geom type="cylinder" size="0.04 0.025" pos="0 -0.03 0" zaxis="0 1 0"/>
        <body name="FR_thigh" pos="0 -0.085 0">
          <inertial pos="0 0 -0.03" mass="1.0" diaginertia="0.0055 0.0055 0.0010"/>
          <joint name="FR_hip" class="joint" axis="0 1 0" range="-0.2 1.95"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.022"/>
          <body name="FR_calf" pos="0 0 -0.21">
            <inertial pos="0 0 -0.1" mass="0.2" diaginertia="0.0010 0.0010 0.00005"/>
            <joint name="FR_knee" class="joint" axis="0 1 0" range="-2.75 -0.75"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.014"/>
            <geom name="FR_foot" class="foot" pos="0 0 -0.21"/>
          </body>
        </body>
      </body>

      <!-- Front left -->
      <body name="FL_hip" pos="0.19 0.05 0">
        <inertial pos="0 0.03 0" mass="0.7" diaginertia="0.0006 0.0009 0.0007"/>
        <joint name="FL_abd" class="joint" axis="1 0 0" range="-0.87 0.87"/>
        <geom type="cylinder" size="0.04 0.025" pos="0 0.03 0" zaxis="0 1 0"/>
        <body name="FL_thigh" pos="0 0.085 0">
          <inertial pos="0 0 -0.03" mass="1.0" diaginertia="0.0055 0.0055 0.0010"/>
          <joint name="FL_hip" class="joint" axis="0 1 0" range="-0.2 1.95"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.022"/>
          <body name="FL_calf" pos="0 0 -0.21">
            <inertial pos="0 0 -0.1" mass="0.2" diaginertia="0.0010 0.0010 0.00005"/>
            <joint name="FL_knee" class="joint" axis="0 1 0" range="-2.75 -0.75"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.014"/>
            <geom name="FL_foot" class="foot" pos="0 0 -0.21"/>
          </body>
        </body>
      </body>

      <!-- Rear right -->
      <body name="RR_hip" pos="-0.19 -0.05 0">
        <inertial pos="0 -0.03 0" mass="0.7" diaginertia="0.0006 0.0009 0.0007"/>
        <joint name="RR_abd" class="joint" axis="1 0 0" range="-0.87 0.87"/>
        <geom type="cylinder" size="0.04 0.025" pos="0 -0.03 0" zaxis="0 1 0"/>
        <body name="RR_thigh" pos="0 -0.085 0">
          <inertial pos="0 0 -0.03" mass="1.0" diaginertia="0.0055 0.0055 0.0010"/>
          <joint name="RR_hip" class="joint" axis="0 1 0" range="-0.2 1.95"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.022"/>
          <body name="RR_calf" pos="0 0 -0.21">
            <inertial pos="0 0 -0.1" mass="0.2" diaginertia="0.0010 0.0010 0.00005"/>
            <joint name="RR_knee" class="joint" axis="0 1 0" range="-2.75 -0.75"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.014"/>
            <geom name="RR_foot" class="foot" pos="0 0 -0.21"/>
          </body>
        </body>
      </body>

      <!-- Rear left -->
      <body name="RL_hip" pos="-0.19 0.05 0">
        <inertial pos="0 0.03 0" mass="0.7" diaginertia="0.0006 0.0009 0.0007"/>
        <joint name="RL_abd" class="joint" axis="1 0 0" range="-0.87 0.87"/>
        <geom type="cylinder" size="0.04 0.025" pos="0 0.03 0" zaxis="0 1 0"/>
        <body name="RL_thigh" pos="0 0.085 0">
          <inertial pos="0 0 -0.03" mass="1.0" diaginertia="0.0055 0.0055 0.0010"/>
          <joint name="RL_hip" class="joint" axis="0 1 0" range="-0.2 1.95"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.022"/>
          <body name="RL_calf" pos="0 0 -0.21">
            <inertial pos="0 0 -0.1" mass="0.2" diaginertia="0.0010 0.0010 0.00005"/>
            <joint name="RL_knee" class="joint" axis="0 1 0" range="-2.75 -0.75"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.21" size="0.014"/>
            <geom name="RL_foot" class="foot" pos="0 0 -0.21"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="FR_abd_lock" class="lock" joint1="FR_abd"/>
    <joint name="FR_hip_lock" class="lock" joint1="FR_hip"/>
    <joint name="FR_knee_lock" class="lock" joint1="FR_knee"/>
    <joint name="FL_abd_lock" class="lock" joint1="FL_abd"/>
    <joint name="FL_hip_lock" class="lock" joint1="FL_hip"/>
    <joint name="FL_knee_lock" class="lock" joint1="FL_knee"/>
    <joint name="RR_abd_lock" class="lock" joint1="RR_abd"/>
    <joint name="RR_hip_lock" class="lock" joint1="RR_hip"/>
    <joint name="RR_knee_lock" class="lock" joint1="RR_knee"/>
    <joint name="RL_abd_lock" class="lock" joint1="RL_abd"/>
    <joint name="RL_hip_lock" class="lock" joint1="RL_hip"/>
    <joint name="RL_knee_lock" class="lock" joint1="RL_knee"/>
  </equality>

  <actuator>
    <motor name="FR_abd" joint="FR_abd" ctrlrange="-25 25"/>
    <motor name="FR_hip" joint="FR_hip" ctrlrange="-25 25"/>
    <motor name="FR_knee" joint="FR_knee" ctrlrange="-25 25"/>
    <motor name="FL_abd" joint="FL_abd" ctrlrange="-25 25"/>
    <motor name="FL_hip" joint="FL_hip" ctrlrange="-25 25"/>
    <motor name="FL_knee" joint="FL_knee" ctrlrange="-25 25"/>
    <motor name="RR_abd" joint="RR_abd" ctrlrange="-25 25"/>
    <motor name="RR_hip" joint="RR_hip" ctrlrange="-25 25"/>
    <motor name="RR_knee" joint="RR_knee" ctrlrange="-25 25"/>
    <motor name="RL_abd" joint="RL_abd" ctrlrange="-25 25"/>
    <motor name="RL_hip" joint="RL_hip" ctrlrange="-25 25"/>
    <motor name="RL_knee" joint="RL_knee" ctrlrange="-25 25"/>
  </actuator>

  <keyframe>
    <!-- standing pose: hip 0.9, knee -1.8 puts the foot under the hip; torso height 0.28 m -->
    <key name="home"
         qpos="0 0 0.283 1 0 0 0
               0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8"
         ctrl="0 0 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
