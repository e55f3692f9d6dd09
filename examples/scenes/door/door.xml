<!--
  Objects of the "door" example scene: a door on a vertical hinge, with a bar handle, standing on the table.
  ula adds the Panda, the table (top at z = 0), a light and a camera around this file (see
  docs/environments.md, "User scenes"). Angles are in radians.

  The frame's origin is the hinge axis on the table; the closed door extends 0.24 m along the frame's -y axis,
  its face toward the robot (-x). Opening swings the free edge toward the robot (0 = closed, 1.5 rad max).
-->
<mujoco model="door">
  <asset>
    <material name="door_wood" rgba="0.62 0.45 0.3 1"/>
    <material name="door_metal" rgba="0.25 0.25 0.28 1"/>
  </asset>
  <worldbody>
    <body name="frame" pos="0.64 0.12 0">
      <geom name="door_post" type="box" size="0.015 0.015 0.12" pos="0.02 0.02 0.12" material="door_wood"/>
      <geom name="door_stop" type="box" size="0.01 0.12 0.005" pos="0.02 -0.12 0.005" material="door_wood"/>
      <body name="door" pos="0 0 0">
        <!-- Stiff limits (0.008 s, twice the 4 ms step): MuJoCo's default lets a pushing hand swing the closed
             door 0.1 rad through its frame. -->
        <joint name="door" type="hinge" axis="0 0 -1" range="0 1.5" damping="0.5" frictionloss="0.1"
               solreflimit="0.008 1" solimplimit="0.99 0.999 0.001" armature="0.01"/>
        <geom name="door_panel" type="box" size="0.006 0.115 0.1" pos="0 -0.12 0.115" material="door_wood"
              mass="0.5"/>
        <geom name="door_bar" type="capsule" fromto="-0.05 -0.2 0.11 -0.05 -0.12 0.11" size="0.008"
              material="door_metal" mass="0.03"/>
        <geom name="door_bar_post1" type="box" size="0.022 0.006 0.006" pos="-0.028 -0.195 0.11"
              material="door_metal" mass="0.01"/>
        <geom name="door_bar_post2" type="box" size="0.022 0.006 0.006" pos="-0.028 -0.125 0.11"
              material="door_metal" mass="0.01"/>
        <site name="handle" pos="-0.05 -0.16 0.11" size="0.012" rgba="0 0.8 0 0.4"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <!-- The door swings on its joint limits, not on contacts with its own frame. -->
    <exclude body1="frame" body2="door"/>
  </contact>
</mujoco>
