<!--
  vqloco go2: the Unitree Go2 quadruped, written for vqloco from the kinematic and inertial figures of
  google-deepmind/mujoco_menagerie unitree_go2/go2_mjx.xml and go2.xml (Copyright Unitree Robotics, BSD-3-Clause
  licence; redistributions of those figures keep this notice). No meshes: primitive geoms only.

  * Link offsets, masses, COMs, inertias, joint axes, joint ranges, joint damping (2 N m s/rad) and armature
    (0.01 kg m^2) are menagerie's. Total mass 15.2 kg. menagerie's Coulomb joint friction (frictionloss 0.2,
    go2.xml) is omitted as it is for the Max: it costs MJX constraint rows (README "solver options").
  * Bodies are in vqloco's leg order FR, FL, RR, RL (= FR, FL, HR, HL), so qpos holds the legs in that order.
    Joint convention as menagerie's and the Max MJCF's: abduction about +x, hip (thigh) and knee (calf) about +y.
  * Only the four foot spheres (r = 0.022 m, friction 0.8 as menagerie's feet) collide, with the floor. The
    trunk box (menagerie's 0.1881 x 0.04675 x 0.057 half extents), thigh boxes (menagerie's) and calf boxes (the
    bounding box of menagerie's two calf cylinders, above the foot) are kept (contype 0) for vqloco's geometric
    fall and jump-obstacle tests; the head, hip and knee cylinders are visual only.
  * Solver options as the Max MJCF's (vqloco README: Newton, 1 iteration, 5 line-search steps, pyramidal cone,
    Euler without eulerdamp, 1/240 s).
  * Torque actuators; their ctrlrange is the upper end of vqloco's randomized limit (vqloco.robots.GO2:
    nominal 23.7 N m for abduction and hip, 45.43 N m for the knee, +-10 %); the PD controller clips to the
    per-env limit.
  * The home keyframe is menagerie's pose (0, 0.9, -1.8) per leg with the trunk raised to 0.2885 m, where the
    feet touch the floor (menagerie's 0.27 m relies on its softer foot contact).
-->
<mujoco model="vqloco_go2">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.004166667" iterations="1" ls_iterations="5" solver="Newton" cone="pyramidal" integrator="Euler">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <default class="go2">
      <joint type="hinge" axis="0 1 0" damping="2" armature="0.01"/>
      <motor ctrlrange="-26.1 26.1"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-1.0472 1.0472"/>
      </default>
      <default class="front_hip">
        <joint range="-1.5708 3.4907"/>
      </default>
      <default class="hind_hip">
        <joint range="-0.5236 4.5379"/>
      </default>
      <default class="knee">
        <joint range="-2.7227 -0.83776"/>
        <motor ctrlrange="-50.1 50.1"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="1" density="0" rgba="0.67 0.69 0.77 1"/>
      </default>
      <default class="body_part">
        <geom type="box" contype="0" conaffinity="0" group="2" density="0" rgba="0.15 0.15 0.17 1"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.022" pos="-0.002 0 -0.213" contype="1" conaffinity="0" condim="3"
              friction="0.8 0.02 0.01" density="0" group="2" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0.2885" childclass="go2">
      <freejoint name="root"/>
      <inertial pos="0.021112 0 -0.005366" quat="-0.000543471 0.713435 -0.00173769 0.700719" mass="6.921"
                diaginertia="0.107027 0.0980771 0.0244531"/>
      <geom name="trunk" class="body_part" size="0.1881 0.04675 0.057"/>
      <geom name="head" class="visual" type="cylinder" size="0.05 0.045" pos="0.285 0 0.01"/>
      <geom name="chin" class="visual" type="sphere" size="0.047" pos="0.293 0 -0.06"/>
      <site name="imu" pos="-0.02557 0 0.04232" size="0.01"/>
      <body name="FR_hip" pos="0.1934 -0.0465 0">
        <inertial pos="-0.0054 -0.00194 -0.000105" quat="0.498237 0.505462 0.499245 0.497014" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="FR_hip_joint" class="abduction"/>
        <geom name="FR_hip_housing" class="visual" type="cylinder" size="0.046 0.02" pos="0 -0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="FR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" quat="0.551623 -0.0200632 0.0847635 0.829533" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="FR_thigh_joint" class="front_hip"/>
          <geom name="FR_thigh" class="body_part" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 0.000622121 -0.141417" quat="0.703508 -0.00450087 0.00154099 0.710672"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="FR_calf_joint" class="knee"/>
            <geom name="FR_calf" class="body_part" size="0.016 0.013 0.09" pos="0.014 0 -0.09"/>
            <geom name="FR_foot" class="foot"/>
            <site name="FR_foot_site" pos="-0.002 0 -0.213" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="FL_hip" pos="0.1934 0.0465 0">
        <inertial pos="-0.0054 0.00194 -0.000105" quat="0.497014 0.499245 0.505462 0.498237" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="FL_hip_joint" class="abduction"/>
        <geom name="FL_hip_housing" class="visual" type="cylinder" size="0.046 0.02" pos="0 0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="FL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" quat="0.829533 0.0847635 -0.0200632 0.551623" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="FL_thigh_joint" class="front_hip"/>
          <geom name="FL_thigh" class="body_part" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 -0.000622121 -0.141417" quat="0.710672 0.00154099 -0.00450087 0.703508"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="FL_calf_joint" class="knee"/>
            <geom name="FL_calf" class="body_part" size="0.016 0.013 0.09" pos="0.014 0 -0.09"/>
            <geom name="FL_foot" class="foot"/>
            <site name="FL_foot_site" pos="-0.002 0 -0.213" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.1934 -0.0465 0">
        <inertial pos="0.0054 -0.00194 -0.000105" quat="0.499245 0.497014 0.498237 0.505462" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="RR_hip_joint" class="abduction"/>
        <geom name="RR_hip_housing" class="visual" type="cylinder" size="0.046 0.02" pos="0 -0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="RR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" quat="0.551623 -0.0200632 0.0847635 0.829533" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="RR_thigh_joint" class="hind_hip"/>
          <geom name="RR_thigh" class="body_part" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 0.000622121 -0.141417" quat="0.703508 -0.00450087 0.00154099 0.710672"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="RR_calf_joint" class="knee"/>
            <geom name="RR_calf" class="body_part" size="0.016 0.013 0.09" pos="0.014 0 -0.09"/>
            <geom name="RR_foot" class="foot"/>
            <site name="RR_foot_site" pos="-0.002 0 -0.213" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.1934 0.0465 0">
        <inertial pos="0.0054 0.00194 -0.000105" quat="0.505462 0.498237 0.497014 0.499245" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="RL_hip_joint" class="abduction"/>
        <geom name="RL_hip_housing" class="visual" type="cylinder" size="0.046 0.02" pos="0 0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="RL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" quat="0.829533 0.0847635 -0.0200632 0.551623" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="RL_thigh_joint" class="hind_hip"/>
          <geom name="RL_thigh" class="body_part" size="0.017 0.01225 0.1065" pos="0 0 -0.1065"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 -0.000622121 -0.141417" quat="0.710672 0.00154099 -0.00450087 0.703508"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="RL_calf_joint" class="knee"/>
            <geom name="RL_calf" class="body_part" size="0.016 0.013 0.09" pos="0.014 0 -0.09"/>
            <geom name="RL_foot" class="foot"/>
            <site name="RL_foot_site" pos="-0.002 0 -0.213" size="0.005"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FR_hip" joint="FR_hip_joint" class="go2"/>
    <motor name="FR_thigh" joint="FR_thigh_joint" class="go2"/>
    <motor name="FR_calf" joint="FR_calf_joint" class="knee"/>
    <motor name="FL_hip" joint="FL_hip_joint" class="go2"/>
    <motor name="FL_thigh" joint="FL_thigh_joint" class="go2"/>
    <motor name="FL_calf" joint="FL_calf_joint" class="knee"/>
    <motor name="RR_hip" joint="RR_hip_joint" class="go2"/>
    <motor name="RR_thigh" joint="RR_thigh_joint" class="go2"/>
    <motor name="RR_calf" joint="RR_calf_joint" class="knee"/>
    <motor name="RL_hip" joint="RL_hip_joint" class="go2"/>
    <motor name="RL_thigh" joint="RL_thigh_joint" class="go2"/>
    <motor name="RL_calf" joint="RL_calf_joint" class="knee"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0.2885 1 0 0 0  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8"
         ctrl="0 0 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
