<!--
  ERS-7 on a flat floor with low obstacles across the walking direction (+x) (neuroevo;
  paper: "low obstacles were built into the simulated environment which could not be
  overcome by individuals with fast oscillating leg movements").

  Obstacles: 20 capsules lying along y (2 m long, radius 8 mm = 16 mm high), every
  0.30 m from x = 0.30 m to x = 6.00 m. A foot ball (r = 12.4 mm) pushed along the floor
  meets a capsule with a contact normal only ~12 deg above horizontal, inside the friction
  cone: a shuffling foot is stopped, a foot lifted by more than ~16 mm passes.
  Collision bits: obstacles contype 2 (the foot spheres only, conaffinity bit 1).

  MJX cost: each foot-obstacle pair is a sphere-capsule collision. max_geom_pairs = 8
  (custom numeric read by MJX only) keeps just the 8 nearest foot-obstacle pairs
  (bounding-sphere distance) per step, so the cost does not grow with the number of
  obstacles; with 0.30 m spacing a foot is near at most one obstacle at a time, so no
  touching pair is ever dropped. C MuJoCo ignores it (it has its own broad phase).
-->
<mujoco model="ers7_obstacles">
  <include file="ers7_scene.xml"/>

  <custom>
    <numeric name="max_geom_pairs" data="8"/>
  </custom>

  <default>
    <default class="obstacle">
      <geom type="capsule" size="0.008" contype="2" conaffinity="0" condim="3"
            friction="1.0 0.005 0.0001" rgba="0.85 0.55 0.2 1"/>
    </default>
  </default>

  <worldbody>
    <geom name="obstacle_00" class="obstacle" fromto="0.30 -1.0 0.008 0.30 1.0 0.008"/>
    <geom name="obstacle_01" class="obstacle" fromto="0.60 -1.0 0.008 0.60 1.0 0.008"/>
    <geom name="obstacle_02" class="obstacle" fromto="0.90 -1.0 0.008 0.90 1.0 0.008"/>
    <geom name="obstacle_03" class="obstacle" fromto="1.20 -1.0 0.008 1.20 1.0 0.008"/>
    <geom name="obstacle_04" class="obstacle" fromto="1.50 -1.0 0.008 1.50 1.0 0.008"/>
    <geom name="obstacle_05" class="obstacle" fromto="1.80 -1.0 0.008 1.80 1.0 0.008"/>
    <geom name="obstacle_06" class="obstacle" fromto="2.10 -1.0 0.008 2.10 1.0 0.008"/>
    <geom name="obstacle_07" class="obstacle" fromto="2.40 -1.0 0.008 2.40 1.0 0.008"/>
    <geom name="obstacle_08" class="obstacle" fromto="2.70 -1.0 0.008 2.70 1.0 0.008"/>
    <geom name="obstacle_09" class="obstacle" fromto="3.00 -1.0 0.008 3.00 1.0 0.008"/>
    <geom name="obstacle_10" class="obstacle" fromto="3.30 -1.0 0.008 3.30 1.0 0.008"/>
    <geom name="obstacle_11" class="obstacle" fromto="3.60 -1.0 0.008 3.60 1.0 0.008"/>
    <geom name="obstacle_12" class="obstacle" fromto="3.90 -1.0 0.008 3.90 1.0 0.008"/>
    <geom name="obstacle_13" class="obstacle" fromto="4.20 -1.0 0.008 4.20 1.0 0.008"/>
    <geom name="obstacle_14" class="obstacle" fromto="4.50 -1.0 0.008 4.50 1.0 0.008"/>
    <geom name="obstacle_15" class="obstacle" fromto="4.80 -1.0 0.008 4.80 1.0 0.008"/>
    <geom name="obstacle_16" class="obstacle" fromto="5.10 -1.0 0.008 5.10 1.0 0.008"/>
    <geom name="obstacle_17" class="obstacle" fromto="5.40 -1.0 0.008 5.40 1.0 0.008"/>
    <geom name="obstacle_18" class="obstacle" fromto="5.70 -1.0 0.008 5.70 1.0 0.008"/>
    <geom name="obstacle_19" class="obstacle" fromto="6.00 -1.0 0.008 6.00 1.0 0.008"/>
  </worldbody>
</mujoco>
