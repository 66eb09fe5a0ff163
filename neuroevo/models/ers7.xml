<!--
  Sony Aibo ERS-7, MJCF model for MuJoCo / MJX (neuroevo).

  Numbers: the project notes ERS7.md (shared material, not in this repository; SONY,
  TEK, WB, UNSW sources). SI units, angles in rad.
  Frame: trunk origin on the centre line midway between the fore and hind J1 axes, at
  J1 height; x forward, y left, z up.

  Kinematic tree: trunk (freejoint "root") with welded neck, head and tail (no joints),
  and four legs LF, RF, LH, RH, each bracket-J1 (fore/aft, axis along y) -> thigh-J2
  (abduction, axis along x; J1 and J2 axes intersect) -> shank-J3 (knee, axis along y)
  -> foot ball (sphere, r = 12.4 mm).

  OPEN-R sign conventions (checked by tests/test_model.py):
    * equal values on left and right legs give mirror-image motion;
    * J1 > 0: fore leg swings forward (axis -y), hind leg swings backward (axis +y);
    * J2 > 0: abduction on all legs (left legs axis +x, right legs axis -x);
    * J3 > 0: fore paw forward and up (axis -y), hind paw backward and up (axis +y);
      J3 = 0: shank straight along the thigh.
  Joint ranges = ERS7.md software limits; actuator ctrlrange = the same limits.

  Masses (ERS7.md, WB guesses): trunk 0.613 (COM (0,0,-0.020)), head 0.190, neck 0.025,
  tail 0.006, per leg bracket 0.050 + thigh 0.073 + shank (with paw) 0.073 -> total 1.618 kg.

  Collisions (MJX cost is dominated by contacts): only
    * the 4 foot spheres with the floor (bit 0) and obstacles (bit 1),
    * the trunk capsule and the 4 knee spheres with the floor (bit 0; falls/kneeling).
  All robot geoms have contype 0, so the robot never collides with itself; the scene's
  floor has contype 1, obstacles contype 2. Head, neck, tail and leg shells are visual.
-->
<mujoco model="ers7">
  <compiler angle="radian" autolimits="true"/>

  <!-- timestep 2 ms: 4 physics substeps per 8 ms actuator frame (125 Hz). 4 ms (2 substeps,
       half the cost) is also stable with these servo gains and contacts (same step peak
       speed, same 2.2 Hz lag, stands still); ERS7Env(timestep=0.004) selects it.
       Euler integrator; joint damping (the servo's back-EMF term) is integrated
       implicitly (eulerdamp on); the servo's kv is small enough to stay explicit.
       Newton solver with 4 iterations / 8 line-search iterations, identical in C MuJoCo
       and MJX (measured MJX vs C qpos difference over 1 s: < 1e-6). -->
  <option timestep="0.002" integrator="Euler" cone="pyramidal" solver="Newton"
          iterations="4" ls_iterations="8"/>

  <default>
    <default class="ers7">
      <!--
        Motor model (one place for all 12 servos). A DC servo with a position loop:
          tau_act = clip(kp * (ctrl - q) - kv * qdot, -TMAX, +TMAX)      (actuator force)
          tau_joint = tau_act - d * qdot                                  (joint damping)
        TMAX = 0.43 N*m (paper: "0.43 Ncm", read as N*m, see ERS7.md).
        d = TMAX / VMAX = 0.43 / 4.99 = 0.08617 N*m*s/rad: linear torque-speed line of a
          DC motor; with the actuator saturated at TMAX and no load the joint speed tends
          to VMAX = 4.99 rad/s = 286 deg/s (paper's maximal angular velocity).
        armature = 6.0e-04 kg*m^2: reflected rotor/gearbox inertia; sets how fast the
          speed approaches VMAX (time constant (armature + link inertia) / d ~ 10-25 ms).
        kp = 6.0 N*m/rad, kv = 0.06 N*m*s/rad: position-loop gains, calibrated
          (tests/test_model.py) so that a large step peaks within 5 % of 4.99 rad/s, the
          force never exceeds 0.43 N*m and a 2.2 Hz, 30 deg sinusoid is followed with a lag
          and a smaller amplitude (paper Fig. 3). Sony's P/I/D registers have no SI meaning.
        The actuator is a 'general' servo: gain kp, bias (0, -kp, -kv), forcerange +-TMAX.
        Measured with the trunk held (C MuJoCo, 2 ms): 1.2 rad step without load peaks at
          4.99 rad/s (J1, J2) and 5.00 rad/s (J3); with gravity on the hanging leg the load
          moves the speed along the torque-speed line (4.56-4.98 rad/s); |force| <= 0.43;
          2.2 Hz, 30 deg sine on J1: amplitude ratio 0.85, phase lag 33 deg; small steps
          overshoot ~6 % (J1); standing torque 0.15 N*m (fore J1), 1.4 deg sag.
        Note: the joint damping acts in addition to the (clipped) actuator force; the net
          motor torque at the joint is tau_act - d * qdot.
        Review: an aiding load L (gravity, the body's momentum) drives the joint
          past VMAX along the same line, v = VMAX * (1 + L / TMAX), with the motor braking
          (generator regime of a DC motor at full PWM). In the tuned gaits J1 peaks at
          5.5-5.8 rad/s (+10-17 %, 4-15 % of the time, net motor torque -0.06..-0.07
          N*m against the motion); J2, J3 stay <= 4.98. Kept as the default: the
          documented figures (paper: max force, max velocity; Sony: recommended speeds)
          are end points of the line and say nothing about back-driven speed; YARS's hard
          ODE-motor limit needs a nested clip that one MuJoCo actuator cannot express (it
          would be a set-point slew limit in every backend's command path). The paper's
          Fig. 3 mechanism is present: tuned gait v1's fore J1 swings 23 deg at 3.4 Hz
          and 39 deg at 1.8 Hz for the same 48 deg command. tests/test_model.py checks
          the line beyond VMAX and bounds the gait's peak speed (<= 1.2 VMAX).
      -->
      <joint type="hinge" damping="0.08617" armature="6.0e-04" limited="true"/>
      <general dyntype="none" gaintype="fixed" biastype="affine"
               gainprm="6.0" biasprm="0 -6.0 -0.06"
               forcerange="-0.43 0.43" forcelimited="true" ctrllimited="true"/>
      <geom contype="0" conaffinity="0" group="1" density="0" rgba="0.92 0.92 0.94 1"/>
      <!-- Software limits (ERS7.md), in rad; degrees in the comments. -->
      <!-- J1 fore: -115 .. +130 deg -->
      <default class="j1_fore">
        <joint range="-2.007129 2.268928"/>
        <general ctrlrange="-2.007129 2.268928"/>
      </default>
      <!-- J1 hind: -130 .. +115 deg -->
      <default class="j1_hind">
        <joint range="-2.268928 2.007129"/>
        <general ctrlrange="-2.268928 2.007129"/>
      </default>
      <!-- J2 all legs: -10 .. +88 deg -->
      <default class="j2">
        <joint range="-0.174533 1.535890"/>
        <general ctrlrange="-0.174533 1.535890"/>
      </default>
      <!-- J3 all legs: -25 .. +122 deg -->
      <default class="j3">
        <joint range="-0.436332 2.129302"/>
        <general ctrlrange="-0.436332 2.129302"/>
      </default>
      <!-- Visual-only geoms: no contacts, no mass (masses are in <inertial>). -->
      <default class="visual">
        <geom contype="0" conaffinity="0" group="1" density="0"/>
      </default>
      <!-- Foot ball: r = 12.4 mm, collides with floor (bit 0) and obstacles (bit 1).
           Rubber paw pad: friction 1.0. -->
      <default class="foot">
        <geom type="sphere" size="0.0124" contype="0" conaffinity="3" condim="3"
              friction="1.0 0.005 0.0001" group="2" density="0" rgba="0.2 0.2 0.2 1"/>
      </default>
      <!-- Knee (elbow) sphere: floor only, so a kneeling robot does not sink. -->
      <default class="knee">
        <geom type="sphere" size="0.014" contype="0" conaffinity="1" condim="3"
              friction="1.0 0.005 0.0001" group="2" density="0" rgba="0.6 0.6 0.65 1"/>
      </default>
      <!-- Trunk collision capsule: floor only (fall detection). -->
      <default class="trunk_collision">
        <geom type="capsule" contype="0" conaffinity="1" condim="3"
              friction="1.0 0.005 0.0001" group="3" density="0" rgba="0.8 0.3 0.3 0.3"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.14177" childclass="ers7">
      <freejoint name="root"/>
      <inertial pos="0 0 -0.020" mass="0.613" diaginertia="0.00116 0.00338 0.00324"/>
      <site name="imu" pos="0 0 0" size="0.005" group="4"/>
      <!-- Shell: x -117..+114, y +-50, z -53..+60 mm (WB mesh extents). -->
      <geom class="visual" type="box" size="0.1155 0.050 0.0565" pos="-0.0015 0 0.0035"/>
      <geom name="trunk_collision" class="trunk_collision" size="0.050"
            fromto="-0.0665 0 -0.003 0.0635 0 -0.003"/>
      <!-- Neck (tilt axis at (+67.5, 0, +19.5) mm, 80 mm long, tilted 49 deg forward) and
           head: welded to the trunk (held fixed, no joints). -->
      <body name="neck" pos="0.0675 0 0.0195">
        <inertial pos="0.0302 0 0.0262" mass="0.025" diaginertia="1.5e-5 1.5e-5 3e-6"/>
        <geom class="visual" type="capsule" size="0.015" fromto="0 0 0 0.0604 0 0.0525"/>
        <body name="head" pos="0.0604 0 0.0525">
          <inertial pos="0.020 0 0.015" mass="0.190" diaginertia="2.0e-4 2.2e-4 1.8e-4"/>
          <geom class="visual" type="box" size="0.050 0.040 0.040" pos="0.020 0 0.020"/>
          <geom class="visual" type="box" size="0.020 0.025 0.018" pos="0.080 0 0.000"/>
          <!-- Nose camera: the front of the muzzle, looking forward, pitched 20 deg down
               (the head held tilted so that a ball on the floor stays in view from
               ~0.2 m); MuJoCo cameras look along their -z, x right, y up. -->
          <camera name="nose" pos="0.100 0 0.000" xyaxes="0 -1 0 0.34202014 0 0.93969262"
                  fovy="45.2"/>
        </body>
      </body>
      <!-- Tail: tilt axis (-102, 0, +33) mm, welded. -->
      <body name="tail" pos="-0.102 0 0.033">
        <inertial pos="-0.020 0 0.015" mass="0.006" diaginertia="1e-6 1e-6 1e-7"/>
        <geom class="visual" type="capsule" size="0.006" fromto="0 0 0 -0.035 0 0.030"/>
      </body>
      <!-- LF: left fore leg. J1/J2 axes meet at (+65.0, +62.5, 0) mm. -->
      <body name="LF_bracket" pos="0.0650 0.0625 0">
        <inertial pos="0 0 0" mass="0.050" diaginertia="8e-6 8e-6 8e-6"/>
        <joint name="LF_j1" class="j1_fore" axis="0 -1 0"/>
        <geom class="visual" type="sphere" size="0.016" rgba="0.75 0.75 0.78 1"/>
        <body name="LF_thigh">
          <inertial pos="0.0052 0.0027 -0.0400" mass="0.073" diaginertia="3.6e-5 3.6e-5 1.2e-5"/>
          <joint name="LF_j2" class="j2" axis="1 0 0"/>
          <geom class="visual" type="capsule" size="0.018" fromto="0 0 -0.008 0.0090 0.0047 -0.0635"/>
          <body name="LF_shank" pos="0.0090 0.0047 -0.0695">
            <inertial pos="-0.0031 0 -0.0400" mass="0.073" diaginertia="3.2e-5 3.2e-5 1.0e-5"/>
            <joint name="LF_j3" class="j3" axis="0 -1 0"/>
            <geom name="LF_knee" class="knee" pos="0 0 0"/>
            <geom class="visual" type="capsule" size="0.013" fromto="0 0 0 -0.0040 0 -0.0522"/>
            <geom name="LF_foot" class="foot" pos="-0.0050 0 -0.0652"/>
          </body>
        </body>
      </body>
      <!-- RF: right fore leg. J1/J2 axes meet at (+65.0, -62.5, 0) mm. -->
      <body name="RF_bracket" pos="0.0650 -0.0625 0">
        <inertial pos="0 0 0" mass="0.050" diaginertia="8e-6 8e-6 8e-6"/>
        <joint name="RF_j1" class="j1_fore" axis="0 -1 0"/>
        <geom class="visual" type="sphere" size="0.016" rgba="0.75 0.75 0.78 1"/>
        <body name="RF_thigh">
          <inertial pos="0.0052 -0.0027 -0.0400" mass="0.073" diaginertia="3.6e-5 3.6e-5 1.2e-5"/>
          <joint name="RF_j2" class="j2" axis="-1 0 0"/>
          <geom class="visual" type="capsule" size="0.018" fromto="0 0 -0.008 0.0090 -0.0047 -0.0635"/>
          <body name="RF_shank" pos="0.0090 -0.0047 -0.0695">
            <inertial pos="-0.0031 0 -0.0400" mass="0.073" diaginertia="3.2e-5 3.2e-5 1.0e-5"/>
            <joint name="RF_j3" class="j3" axis="0 -1 0"/>
            <geom name="RF_knee" class="knee" pos="0 0 0"/>
            <geom class="visual" type="capsule" size="0.013" fromto="0 0 0 -0.0040 0 -0.0522"/>
            <geom name="RF_foot" class="foot" pos="-0.0050 0 -0.0652"/>
          </body>
        </body>
      </body>
      <!-- LH: left hind leg. J1/J2 axes meet at (-65.0, +62.5, 0) mm. -->
      <body name="LH_bracket" pos="-0.0650 0.0625 0">
        <inertial pos="0 0 0" mass="0.050" diaginertia="8e-6 8e-6 8e-6"/>
        <joint name="LH_j1" class="j1_hind" axis="0 1 0"/>
        <geom class="visual" type="sphere" size="0.016" rgba="0.75 0.75 0.78 1"/>
        <body name="LH_thigh">
          <inertial pos="-0.0052 0.0027 -0.0400" mass="0.073" diaginertia="3.6e-5 3.6e-5 1.2e-5"/>
          <joint name="LH_j2" class="j2" axis="1 0 0"/>
          <geom class="visual" type="capsule" size="0.018" fromto="0 0 -0.008 -0.0090 0.0047 -0.0635"/>
          <body name="LH_shank" pos="-0.0090 0.0047 -0.0695">
            <inertial pos="0.0081 0 -0.0400" mass="0.073" diaginertia="3.2e-5 3.2e-5 1.0e-5"/>
            <joint name="LH_j3" class="j3" axis="0 1 0"/>
            <geom name="LH_knee" class="knee" pos="0 0 0"/>
            <geom class="visual" type="capsule" size="0.013" fromto="0 0 0 0.0108 0 -0.0530"/>
            <geom name="LH_foot" class="foot" pos="0.0135 0 -0.0663"/>
          </body>
        </body>
      </body>
      <!-- RH: right hind leg. J1/J2 axes meet at (-65.0, -62.5, 0) mm. -->
      <body name="RH_bracket" pos="-0.0650 -0.0625 0">
        <inertial pos="0 0 0" mass="0.050" diaginertia="8e-6 8e-6 8e-6"/>
        <joint name="RH_j1" class="j1_hind" axis="0 1 0"/>
        <geom class="visual" type="sphere" size="0.016" rgba="0.75 0.75 0.78 1"/>
        <body name="RH_thigh">
          <inertial pos="-0.0052 -0.0027 -0.0400" mass="0.073" diaginertia="3.6e-5 3.6e-5 1.2e-5"/>
          <joint name="RH_j2" class="j2" axis="-1 0 0"/>
          <geom class="visual" type="capsule" size="0.018" fromto="0 0 -0.008 -0.0090 -0.0047 -0.0635"/>
          <body name="RH_shank" pos="-0.0090 -0.0047 -0.0695">
            <inertial pos="0.0081 0 -0.0400" mass="0.073" diaginertia="3.2e-5 3.2e-5 1.0e-5"/>
            <joint name="RH_j3" class="j3" axis="0 1 0"/>
            <geom name="RH_knee" class="knee" pos="0 0 0"/>
            <geom class="visual" type="capsule" size="0.013" fromto="0 0 0 0.0108 0 -0.0530"/>
            <geom name="RH_foot" class="foot" pos="0.0135 0 -0.0663"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- 12 position servos, named like their joints, order LF, RF, LH, RH x j1, j2, j3. -->
  <actuator>
    <general name="LF_j1" joint="LF_j1" class="j1_fore"/>
    <general name="LF_j2" joint="LF_j2" class="j2"/>
    <general name="LF_j3" joint="LF_j3" class="j3"/>
    <general name="RF_j1" joint="RF_j1" class="j1_fore"/>
    <general name="RF_j2" joint="RF_j2" class="j2"/>
    <general name="RF_j3" joint="RF_j3" class="j3"/>
    <general name="LH_j1" joint="LH_j1" class="j1_hind"/>
    <general name="LH_j2" joint="LH_j2" class="j2"/>
    <general name="LH_j3" joint="LH_j3" class="j3"/>
    <general name="RH_j1" joint="RH_j1" class="j1_hind"/>
    <general name="RH_j2" joint="RH_j2" class="j2"/>
    <general name="RH_j3" joint="RH_j3" class="j3"/>
  </actuator>

  <sensor>
    <!-- 12 joint angle sensors S1-S3 per leg, same order as the actuators. -->
    <jointpos name="LF_j1_pos" joint="LF_j1"/>
    <jointpos name="LF_j2_pos" joint="LF_j2"/>
    <jointpos name="LF_j3_pos" joint="LF_j3"/>
    <jointpos name="RF_j1_pos" joint="RF_j1"/>
    <jointpos name="RF_j2_pos" joint="RF_j2"/>
    <jointpos name="RF_j3_pos" joint="RF_j3"/>
    <jointpos name="LH_j1_pos" joint="LH_j1"/>
    <jointpos name="LH_j2_pos" joint="LH_j2"/>
    <jointpos name="LH_j3_pos" joint="LH_j3"/>
    <jointpos name="RH_j1_pos" joint="RH_j1"/>
    <jointpos name="RH_j2_pos" joint="RH_j2"/>
    <jointpos name="RH_j3_pos" joint="RH_j3"/>
    <!-- Trunk state (world frame position / orientation, body-frame rates). -->
    <framepos name="trunk_pos" objtype="site" objname="imu"/>
    <framequat name="trunk_quat" objtype="site" objname="imu"/>
    <gyro name="trunk_gyro" site="imu"/>
    <velocimeter name="trunk_vel" site="imu"/>
    <!-- Foot contacts (any geom: floor or obstacle): number of contacts found (>=1 means touching).
         No reduce: "found" counts every matching contact whatever the reduction, and
         without one MJX and MuJoCo Warp skip sorting the matches each step. -->
    <contact name="LF_foot_contact" geom1="LF_foot" data="found" num="1"/>
    <contact name="RF_foot_contact" geom1="RF_foot" data="found" num="1"/>
    <contact name="LH_foot_contact" geom1="LH_foot" data="found" num="1"/>
    <contact name="RH_foot_contact" geom1="RH_foot" data="found" num="1"/>
    <contact name="trunk_contact" geom1="trunk_collision" data="found" num="1"/>
  </sensor>

  <!-- Standing pose: Sony stance J1 = J2 = 0, J3 = 30 deg; trunk placed so the feet
       rest on the floor (z = 0), settled for 2 s in simulation. ctrl = the set points. -->
  <keyframe>
    <key name="home" qpos="0 0 0.14177 0.999887 0.000000 0.015001 0.000000 0.024684 0.002949 0.543655 0.024684 0.002949 0.543655 0.015241 0.001751 0.534960 0.015241 0.001751 0.534960" ctrl="0 0 0.523599 0 0 0.523599 0 0 0.523599 0 0 0.523599"/>
  </keyframe>
</mujoco>
