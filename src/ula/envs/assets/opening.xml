<!--
  Opening: a Panda on a table and a drawer cabinet. The drawer slides toward the robot on a slide joint
  (0 = closed, 0.25 m = fully open). A bar handle stands 8 cm off the drawer front so the hand can hook it.
  The cabinet's placement (x, y, yaw) is set per episode by the environment (see docs/environments.md).
-->
<mujoco model="opening">
  <include file="panda.xml"/>
  <option timestep="0.004"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.3 0.25" rgb2="0.4 0.35 0.3" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="6 6"/>
    <material name="wood" rgba="0.62 0.45 0.3 1"/>
    <material name="front" rgba="0.75 0.58 0.4 1"/>
  </asset>
  <worldbody>
    <light pos="0.5 0 2" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="1.6 -1.1 1.1" xyaxes="0.57 0.82 0 -0.35 0.25 0.9"/>
    <geom name="table" class="surface" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" material="table"/>
    <body name="cabinet" pos="0.66 0 0">
      <geom name="cab_bottom" type="box" size="0.16 0.17 0.005" pos="0.16 0 0.005" material="wood"/>
      <geom name="cab_top" type="box" size="0.16 0.17 0.005" pos="0.16 0 0.125" material="wood"/>
      <geom name="cab_left" type="box" size="0.16 0.005 0.06" pos="0.16 0.165 0.065" material="wood"/>
      <geom name="cab_right" type="box" size="0.16 0.005 0.06" pos="0.16 -0.165 0.065" material="wood"/>
      <geom name="cab_back" type="box" size="0.005 0.17 0.06" pos="0.315 0 0.065" material="wood"/>
      <body name="drawer" pos="0 0 0">
        <joint name="drawer" type="slide" axis="-1 0 0" range="0 0.25" damping="8" frictionloss="0.5"
               armature="0.05"/>
        <geom name="drawer_front" type="box" size="0.008 0.158 0.056" pos="-0.008 0 0.066" material="front"
              mass="0.4"/>
        <geom name="drawer_bottom" type="box" size="0.15 0.15 0.004" pos="0.15 0 0.016" material="wood"
              mass="0.3"/>
        <geom name="drawer_left" type="box" size="0.15 0.004 0.035" pos="0.15 0.146 0.05" material="wood"
              mass="0.1"/>
        <geom name="drawer_right" type="box" size="0.15 0.004 0.035" pos="0.15 -0.146 0.05" material="wood"
              mass="0.1"/>
        <geom name="drawer_back" type="box" size="0.004 0.15 0.035" pos="0.296 0 0.05" material="wood"
              mass="0.1"/>
        <geom name="handle_bar" type="capsule" fromto="-0.08 -0.07 0.095 -0.08 0.07 0.095" size="0.01"
              rgba="0.25 0.25 0.28 1" mass="0.05"/>
        <geom name="handle_post_l" type="box" size="0.032 0.008 0.008" pos="-0.048 0.065 0.095"
              rgba="0.25 0.25 0.28 1" mass="0.02"/>
        <geom name="handle_post_r" type="box" size="0.032 0.008 0.008" pos="-0.048 -0.065 0.095"
              rgba="0.25 0.25 0.28 1" mass="0.02"/>
        <site name="handle" pos="-0.08 0 0.095" size="0.012" rgba="0 0.8 0 0.4"/>
      </body>
    </body>
  </worldbody>
</mujoco>
