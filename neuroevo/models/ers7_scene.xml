<!--
  ERS-7 on a flat floor (neuroevo). The floor is one plane: the cheapest contact in MJX.
  Floor collision bits: contype 1 (collides with the feet, knees and trunk capsule of
  ers7.xml, which have conaffinity bit 0).
-->
<mujoco model="ers7_scene">
  <include file="ers7.xml"/>

  <statistic center="0 0 0.1" extent="0.6"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="120" elevation="-20"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="groundplane"
          contype="1" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"/>
    <camera name="track" mode="trackcom" pos="0.6 -0.9 0.45" xyaxes="0.83 0.55 0 -0.2 0.3 0.93"/>
  </worldbody>
</mujoco>
