<!-- Flat-ground scene: the vqloco Go2 on a plane, as scene.xml is for the Max. Floor friction is the nominal
     value of the randomized range U(0.9, 2.0); foot friction (0.8) is below it, so MuJoCo's max-rule makes the
     floor decide. -->
<mujoco model="vqloco_go2_scene">
  <include file="go2.xml"/>

  <statistic center="0 0 0.2" extent="1.0"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-20" offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.4 0.6 0.8" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="groundplane" contype="0" conaffinity="1"
          condim="3" friction="1.0 0.02 0.01"/>
  </worldbody>
</mujoco>
