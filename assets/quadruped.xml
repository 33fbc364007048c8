<!--
  vqloco quadruped: the Tencent Max robot of "Learning Highly Dynamic Behaviors for Quadrupedal Robots",
  written from the kinematic and inertial figures of max.urdf (see ../shared/data/README.md, section 4).

  * Link offsets, masses, COMs and inertias are the URDF's. The fixed wheel links are fused into the thighs
    (their mass and inertia are included in the thigh inertials) and the two 1 g handle links into the trunk;
    the massless foot links become foot spheres (r = 0.025 m) on the calves. Total mass 13.0002 kg.
  * Joint convention: hip (abduction) about +x, thigh and knee about +y. max.urdf turns thigh and knee about -y,
    so q_ours = (1, -1, -1) * q_max per leg (vqloco.robot.MAX_JOINT_SIGN). Ranges are converted accordingly.
  * Joint damping 0.1 N m s/rad as in the URDF. The URDF's Coulomb friction (0.5 N m) is omitted by default:
    in MJX it costs 12 extra constraint rows per step (see README "solver options").
  * Only the foot spheres collide (with the floor). Trunk, thigh and calf boxes are kept (contype 0) so that
    falls and jump-obstacle contacts are detected geometrically (vqloco.envs.obstacles.box_lowest_z).
  * Torque actuators with ctrlrange +-20 N m (the upper bound of the randomized limit); the per-env limit is
    applied by the PD controller's clip.
-->
<mujoco model="vqloco_max">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.004166667" iterations="1" ls_iterations="5" solver="Newton" cone="pyramidal" integrator="Euler">
    <flag eulerdamp="disable"/>
  </option>

  <default>
    <default class="max">
      <joint type="hinge" damping="0.1" armature="0.0"/>
      <motor ctrlrange="-20 20"/>
      <default class="hip">
        <joint axis="1 0 0"/>
      </default>
      <default class="thigh">
        <joint axis="0 1 0" range="-1.2217 4.3633"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="1" density="0" rgba="0.15 0.15 0.15 1"/>
      </default>
      <default class="body_part">
        <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.3 0.3 0.32 1"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.025" contype="1" conaffinity="0" condim="3" friction="0.8 0.02 0.01"
              density="0" group="2" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.3235" childclass="max">
      <freejoint name="root"/>
      <inertial mass="5.77055" pos="-0.004602 0.003066 0.009506" quat="0.015996 0.707803 0.009191 0.706169"
                diaginertia="0.121113 0.105854 0.047833"/>
      <geom name="trunk" class="body_part" type="box" size="0.1415 0.1025 0.055"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <body name="FR_hip" pos="0.195 -0.06 0">
        <inertial mass="0.60318142" pos="-0.00287 0.000346 -0.000467" quat="0.516763 0.479582 0.470679 0.530489" diaginertia="0.000648 0.000416 0.000365"/>
        <joint name="FR_hip_joint" class="hip" range="-0.872 0.697"/>
        <geom name="FR_hip_housing" class="visual" type="cylinder" size="0.047 0.01275" quat="0.707107 0.707107 0 0"/>
        <body name="FR_thigh" pos="0 -0.09 0">
          <inertial mass="0.940760" pos="-0.000656 0.021715 -0.039666" quat="0.999871 -0.014915 -0.002381 0.005468" diaginertia="0.005858 0.005721 0.000988"/>
          <joint name="FR_thigh_joint" class="thigh"/>
          <geom name="FR_thigh" class="body_part" type="box" size="0.0175 0.0125 0.1" pos="0 0 -0.1"/>
          <geom name="FR_knee_housing" class="visual" type="cylinder" size="0.047 0.0125" pos="0 0.03 0" quat="0.707107 0.707107 0 0"/>
          <body name="FR_calf" pos="0 0 -0.2115">
            <inertial mass="0.16887830" pos="0.001549 0 -0.124416" quat="0.70671 -0.016777 -0.016706 0.707107" diaginertia="0.00153 0.001519 3.1e-05"/>
            <joint name="FR_knee_joint" class="knee" range="-2.544 2.4496"/>
            <geom name="FR_calf" class="body_part" type="box" size="0.009 0.01 0.12" pos="0 0 -0.105"/>
            <geom name="FR_foot" class="foot" pos="0 0 -0.24"/>
            <site name="FR_foot_site" pos="0 0 -0.24" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="FL_hip" pos="0.195 0.06 0">
        <inertial mass="0.60318142" pos="-0.00287 -0.000346 -0.000467" quat="0.530489 0.470679 0.479582 0.516763" diaginertia="0.000648 0.000416 0.000365"/>
        <joint name="FL_hip_joint" class="hip" range="-0.697 0.872"/>
        <geom name="FL_hip_housing" class="visual" type="cylinder" size="0.047 0.01275" quat="0.707107 0.707107 0 0"/>
        <body name="FL_thigh" pos="0 0.09 0">
          <inertial mass="0.940760" pos="-0.000656 -0.021715 -0.039666" quat="0.999871 0.014915 -0.002381 -0.005468" diaginertia="0.005858 0.005721 0.000988"/>
          <joint name="FL_thigh_joint" class="thigh"/>
          <geom name="FL_thigh" class="body_part" type="box" size="0.0175 0.0125 0.1" pos="0 0 -0.1"/>
          <geom name="FL_knee_housing" class="visual" type="cylinder" size="0.047 0.0125" pos="0 -0.03 0" quat="0.707107 0.707107 0 0"/>
          <body name="FL_calf" pos="0 0 -0.2115">
            <inertial mass="0.16887830" pos="0.001549 0 -0.124416" quat="0.70671 -0.016777 -0.016706 0.707107" diaginertia="0.00153 0.001519 3.1e-05"/>
            <joint name="FL_knee_joint" class="knee" range="-2.544 2.4496"/>
            <geom name="FL_calf" class="body_part" type="box" size="0.009 0.01 0.12" pos="0 0 -0.105"/>
            <geom name="FL_foot" class="foot" pos="0 0 -0.24"/>
            <site name="FL_foot_site" pos="0 0 -0.24" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="HR_hip" pos="-0.195 -0.06 0">
        <inertial mass="0.60318142" pos="0.00287 0.000346 -0.000467" quat="0.470679 0.530489 0.516763 0.479582" diaginertia="0.000648 0.000416 0.000365"/>
        <joint name="HR_hip_joint" class="hip" range="-0.872 0.697"/>
        <geom name="HR_hip_housing" class="visual" type="cylinder" size="0.047 0.01275" quat="0.707107 0.707107 0 0"/>
        <body name="HR_thigh" pos="0 -0.09 0">
          <inertial mass="1.010434" pos="-0.000683 0.017416 -0.04768" quat="0.847509 -0.064857 0.045225 0.524858" diaginertia="0.008057 0.007897 0.001648"/>
          <joint name="HR_thigh_joint" class="thigh"/>
          <geom name="HR_thigh" class="body_part" type="box" size="0.0175 0.0125 0.1" pos="0 0 -0.1"/>
          <geom name="HR_knee_housing" class="visual" type="cylinder" size="0.047 0.0125" pos="0 0.03 0" quat="0.707107 0.707107 0 0"/>
          <body name="HR_calf" pos="0 0 -0.2115">
            <inertial mass="0.28839466" pos="0.001714 -0.000158 -0.086713" quat="0.701043 -0.015339 -0.013629 0.712824" diaginertia="0.002097 0.002084 6.2e-05"/>
            <joint name="HR_knee_joint" class="knee" range="-2.5855 2.3995"/>
            <geom name="HR_calf" class="body_part" type="box" size="0.009 0.01 0.12" pos="0 0 -0.105"/>
            <geom name="HR_foot" class="foot" pos="0 0 -0.24"/>
            <site name="HR_foot_site" pos="0 0 -0.24" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="HL_hip" pos="-0.195 0.06 0">
        <inertial mass="0.60318142" pos="0.00287 -0.000346 -0.000467" quat="0.479582 0.516763 0.530489 0.470679" diaginertia="0.000648 0.000416 0.000365"/>
        <joint name="HL_hip_joint" class="hip" range="-0.697 0.872"/>
        <geom name="HL_hip_housing" class="visual" type="cylinder" size="0.047 0.01275" quat="0.707107 0.707107 0 0"/>
        <body name="HL_thigh" pos="0 0.09 0">
          <inertial mass="1.010434" pos="-0.000683 -0.017416 -0.04768" quat="0.84029 0.062845 -0.048244 0.536316" diaginertia="0.008051 0.007903 0.001648"/>
          <joint name="HL_thigh_joint" class="thigh"/>
          <geom name="HL_thigh" class="body_part" type="box" size="0.0175 0.0125 0.1" pos="0 0 -0.1"/>
          <geom name="HL_knee_housing" class="visual" type="cylinder" size="0.047 0.0125" pos="0 -0.03 0" quat="0.707107 0.707107 0 0"/>
          <body name="HL_calf" pos="0 0 -0.2115">
            <inertial mass="0.28839466" pos="0.001714 0.000158 -0.086713" quat="0.712824 -0.013629 -0.015339 0.701043" diaginertia="0.002097 0.002084 6.2e-05"/>
            <joint name="HL_knee_joint" class="knee" range="-2.5855 2.3995"/>
            <geom name="HL_calf" class="body_part" type="box" size="0.009 0.01 0.12" pos="0 0 -0.105"/>
            <geom name="HL_foot" class="foot" pos="0 0 -0.24"/>
            <site name="HL_foot_site" pos="0 0 -0.24" size="0.005"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FR_hip" joint="FR_hip_joint" class="max"/>
    <motor name="FR_thigh" joint="FR_thigh_joint" class="max"/>
    <motor name="FR_knee" joint="FR_knee_joint" class="max"/>
    <motor name="FL_hip" joint="FL_hip_joint" class="max"/>
    <motor name="FL_thigh" joint="FL_thigh_joint" class="max"/>
    <motor name="FL_knee" joint="FL_knee_joint" class="max"/>
    <motor name="HR_hip" joint="HR_hip_joint" class="max"/>
    <motor name="HR_thigh" joint="HR_thigh_joint" class="max"/>
    <motor name="HR_knee" joint="HR_knee_joint" class="max"/>
    <motor name="HL_hip" joint="HL_hip_joint" class="max"/>
    <motor name="HL_thigh" joint="HL_thigh_joint" class="max"/>
    <motor name="HL_knee" joint="HL_knee_joint" class="max"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0.3235 1 0 0 0  0 0.9 -1.7  0 0.9 -1.7  0 0.9 -1.7  0 0.9 -1.7"
         ctrl="0 0 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
