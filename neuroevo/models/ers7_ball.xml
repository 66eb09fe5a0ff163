<!--
  ERS-7 on the flat floor of ers7_scene.xml with a ball (neuroevo, the follow-ball task).

  The ball: 8 cm across (the four-legged league's size), orange. A mocap body: the task
  moves it (the tropism sensor sees it by geometry, neuroevo/simulation/tropism.py), the physics
  does not (contype = conaffinity = 0: nothing touches it), so the robot's dynamics are
  those of ers7_scene.xml. Its start position (1.5 m ahead) is for the viewer; tasks and
  protocols set ``mocap_pos``.
-->
<mujoco model="ers7_ball">
  <include file="ers7_scene.xml"/>

  <worldbody>
    <body name="ball" mocap="true" pos="1.5 0 0.04">
      <geom name="ball" type="sphere" size="0.04" rgba="1.0 0.45 0.0 1" contype="0"
            conaffinity="0" density="0"/>
    </body>
  </worldbody>
</mujoco>
