<!--
  Unitree Go1, written for catwalk_jax from Unitree's published go1 description (BSD-3):
  link offsets, masses, inertias (centre of mass, principal moments and axes), joint ranges
  and torque limits. Primitive geoms only, no meshes.

  Collision: only the four foot spheres collide, and only with the terrain (the loader adds a
  heightfield with contype=1 conaffinity=0; feet have contype=0 conaffinity=1, so feet never
  touch each other). Trunk, thigh and calf contact with the ground is found from the
  heightmap in env.py, because MJX heightfield-vs-capsule/box collisions cost about 10x.

  Solver, chosen for MJX (impl="jax"):
  - timestep 0.004 s: 5 physics steps per 50 Hz control step, as MuJoCo Playground's Go1.
  - Euler integrator with eulerdamp disabled: the only integrator that stays on top of a
    heightfield at iterations=1 (measured in shared/research/mjx.md); there is no passive
    joint damping to integrate implicitly, the PD damping is applied in the env's torques.
  - Newton solver, iterations 1, ls_iterations 5: Newton converges in about one iteration for
    this contact count; more iterations run a while_loop that, under vmap, waits for the
    slowest env.
  - pyramidal cone: elliptic cones cost about 10% more in MJX and buy nothing at condim 3.
  - dense Jacobian: nv=18 is small; dense is 10-20% faster on GPU.
-->
<mujoco model="go1">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.004" integrator="Euler" solver="Newton" iterations="1" ls_iterations="5"
          cone="pyramidal" jacobian="dense">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <default class="go1">
      <geom contype="0" conaffinity="0" group="1" density="0" rgba="0.15 0.15 0.17 1"/>
      <joint axis="0 1 0" armature="0.01" damping="0" frictionloss="0"/>
      <motor ctrllimited="true"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-0.863 0.863"/>
        <motor ctrlrange="-23.7 23.7"/>
      </default>
      <default class="hip">
        <joint range="-0.686 4.501"/>
        <motor ctrlrange="-23.7 23.7"/>
      </default>
      <default class="knee">
        <joint range="-2.818 -0.888"/>
        <motor ctrlrange="-35.55 35.55"/>
      </default>
      <default class="thigh_geom">
        <geom type="capsule" size="0.022" fromto="0 0 0 0 0 -0.19" rgba="0.75 0.75 0.78 1"/>
      </default>
      <default class="calf_geom">
        <geom type="capsule" size="0.012" fromto="0 0 0 0 0 -0.2"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.023" pos="0 0 -0.213" contype="0" conaffinity="1" condim="3"
              group="0" rgba="0.05 0.05 0.05 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.34" childclass="go1">
      <camera name="tracking" mode="trackcom" pos="0.4 -1.2 0.45" xyaxes="1 0.33 0 -0.1 0.3 1"/>
      <camera name="side" mode="trackcom" pos="0 -1.3 0.1" xyaxes="1 0 0 0 0 1"/>
      <!-- Go1's front stereo camera; env.py re-aims the depth ray-march from this frame. -->
      <camera name="front" pos="0.2785 0.0125 0.0167" xyaxes="0 -1 0 0 0 1" fovy="58"/>
      <inertial pos="0.0223 0.002 -0.0005" quat="-0.00342088 0.705204 0.000106698 0.708996" mass="5.204"
                diaginertia="0.0716565 0.0630105 0.0168101"/>
      <freejoint name="root"/>
      <geom name="trunk" type="box" size="0.1881 0.04675 0.057" rgba="0.2 0.2 0.24 1"/>
      <geom name="head" type="box" pos="0.2 0 0.005" size="0.02 0.045 0.045"/>
      <site name="imu" pos="0 0 0" size="0.01"/>

      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <inertial pos="-0.0049166 0.00762615 -8.865e-05" quat="0.507341 0.514169 0.495027 0.482891" mass="0.68"
                  diaginertia="0.000734064 0.000468438 0.000398719"/>
        <joint name="FR_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.045 0" quat="1 1 0 0"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.00304722 0.019315 -0.0305004" quat="0.65243 -0.0272313 0.0775126 0.753383" mass="1.009"
                    diaginertia="0.00478717 0.00460903 0.000709268"/>
          <joint name="FR_thigh_joint" class="hip"/>
          <geom class="thigh_geom"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592"
                      mass="0.195862" diaginertia="0.00149767 0.00148468 3.58427e-05"/>
            <joint name="FR_calf_joint" class="knee"/>
            <geom class="calf_geom"/>
            <geom name="FR_foot" class="foot"/>
            <site name="FR_foot" pos="0 0 -0.213" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.0049166 -0.00762615 -8.865e-05" quat="0.482891 0.495027 0.514169 0.507341" mass="0.68"
                  diaginertia="0.000734064 0.000468438 0.000398719"/>
        <joint name="FL_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.045 0" quat="1 1 0 0"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <inertial pos="-0.00304722 -0.019315 -0.0305004" quat="0.753383 0.0775126 -0.0272313 0.65243" mass="1.009"
                    diaginertia="0.00478717 0.00460903 0.000709268"/>
          <joint name="FL_thigh_joint" class="hip"/>
          <geom class="thigh_geom"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592"
                      mass="0.195862" diaginertia="0.00149767 0.00148468 3.58427e-05"/>
            <joint name="FL_calf_joint" class="knee"/>
            <geom class="calf_geom"/>
            <geom name="FL_foot" class="foot"/>
            <site name="FL_foot" pos="0 0 -0.213" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.0049166 0.00762615 -8.865e-05" quat="0.495027 0.482891 0.507341 0.514169" mass="0.68"
                  diaginertia="0.000734064 0.000468438 0.000398719"/>
        <joint name="RR_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.045 0" quat="1 1 0 0"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.00304722 0.019315 -0.0305004" quat="0.65243 -0.0272313 0.0775126 0.753383" mass="1.009"
                    diaginertia="0.00478717 0.00460903 0.000709268"/>
          <joint name="RR_thigh_joint" class="hip"/>
          <geom class="thigh_geom"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592"
                      mass="0.195862" diaginertia="0.00149767 0.00148468 3.58427e-05"/>
            <joint name="RR_calf_joint" class="knee"/>
            <geom class="calf_geom"/>
            <geom name="RR_foot" class="foot"/>
            <site name="RR_foot" pos="0 0 -0.213" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.0049166 -0.00762615 -8.865e-05" quat="0.514169 0.507341 0.482891 0.495027" mass="0.68"
                  diaginertia="0.000734064 0.000468438 0.000398719"/>
        <joint name="RL_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.045 0" quat="1 1 0 0"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <inertial pos="-0.00304722 -0.019315 -0.0305004" quat="0.753383 0.0775126 -0.0272313 0.65243" mass="1.009"
                    diaginertia="0.00478717 0.00460903 0.000709268"/>
          <joint name="RL_thigh_joint" class="hip"/>
          <geom class="thigh_geom"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" quat="0.691246 0.00357467 0.00511118 0.722592"
                      mass="0.195862" diaginertia="0.00149767 0.00148468 3.58427e-05"/>
            <joint name="RL_calf_joint" class="knee"/>
            <geom class="calf_geom"/>
            <geom name="RL_foot" class="foot"/>
            <site name="RL_foot" pos="0 0 -0.213" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Torque motors: the env computes PD torques itself (gains are randomised per env) and
       clips them to Go1's limits, which the ctrlrange repeats as a second guard. -->
  <actuator>
    <motor name="FR_hip" joint="FR_hip_joint" class="abduction"/>
    <motor name="FR_thigh" joint="FR_thigh_joint" class="hip"/>
    <motor name="FR_calf" joint="FR_calf_joint" class="knee"/>
    <motor name="FL_hip" joint="FL_hip_joint" class="abduction"/>
    <motor name="FL_thigh" joint="FL_thigh_joint" class="hip"/>
    <motor name="FL_calf" joint="FL_calf_joint" class="knee"/>
    <motor name="RR_hip" joint="RR_hip_joint" class="abduction"/>
    <motor name="RR_thigh" joint="RR_thigh_joint" class="hip"/>
    <motor name="RR_calf" joint="RR_calf_joint" class="knee"/>
    <motor name="RL_hip" joint="RL_hip_joint" class="abduction"/>
    <motor name="RL_thigh" joint="RL_thigh_joint" class="hip"/>
    <motor name="RL_calf" joint="RL_calf_joint" class="knee"/>
  </actuator>

  <!-- Default pose: abduction tucked inward by 0.1 rad, hip 0.8, knee -1.5 rad; the trunk
       origin then stands 0.3177 m above the foot centres, 0.341 m above flat ground (a PD
       hold at Kp 30 sags to about 0.31 m). -->
  <keyframe>
    <key name="home" qpos="0 0 0.341 1 0 0 0  0.1 0.8 -1.5  -0.1 0.8 -1.5  0.1 0.8 -1.5  -0.1 0.8 -1.5"/>
  </keyframe>
</mujoco>
