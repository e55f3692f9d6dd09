<!--
  Reaching: a Panda on a table and three cups in a row. The cups are static (no joints): only the arm moves.
  Each cup has a target site 3 cm above the centre of its rim, where the end-effector "reaches the cup". The
  row's placement (x, y, yaw) is set per episode by the environment (see docs/environments.md).
-->
<mujoco model="reaching">
  <include file="panda.xml"/>
  <option timestep="0.004"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.3 0.25" rgb2="0.4 0.35 0.3" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="6 6"/>
    <material name="cup1" rgba="0.85 0.3 0.25 1"/>
    <material name="cup2" rgba="0.3 0.7 0.3 1"/>
    <material name="cup3" rgba="0.25 0.4 0.85 1"/>
  </asset>
  <worldbody>
    <light pos="0.5 0 2" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="1.6 -1.1 1.1" xyaxes="0.57 0.82 0 -0.35 0.25 0.9"/>
    <geom name="table" class="surface" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" material="table"/>
    <!-- Row frame: origin at the middle cup's base centre, the cups 0.2 m apart along its y axis. -->
    <body name="cups" pos="0.52 0 0">
      <body name="cup1" pos="0 -0.2 0">
        <geom name="cup1_bottom" type="cylinder" size="0.04 0.003" pos="0 0 0.003" material="cup1"/>
        <geom name="cup1_wall0" type="box" size="0.0025 0.0147 0.045" pos="0.0375 0 0.045" euler="0 0 0" material="cup1"/>
        <geom name="cup1_wall1" type="box" size="0.0025 0.0147 0.045" pos="0.0303 0.022 0.045" euler="0 0 0.6283" material="cup1"/>
        <geom name="cup1_wall2" type="box" size="0.0025 0.0147 0.045" pos="0.0116 0.0357 0.045" euler="0 0 1.2566" material="cup1"/>
        <geom name="cup1_wall3" type="box" size="0.0025 0.0147 0.045" pos="-0.0116 0.0357 0.045" euler="0 0 1.885" material="cup1"/>
        <geom name="cup1_wall4" type="box" size="0.0025 0.0147 0.045" pos="-0.0303 0.022 0.045" euler="0 0 2.5133" material="cup1"/>
        <geom name="cup1_wall5" type="box" size="0.0025 0.0147 0.045" pos="-0.0375 0 0.045" euler="0 0 3.1416" material="cup1"/>
        <geom name="cup1_wall6" type="box" size="0.0025 0.0147 0.045" pos="-0.0303 -0.022 0.045" euler="0 0 3.7699" material="cup1"/>
        <geom name="cup1_wall7" type="box" size="0.0025 0.0147 0.045" pos="-0.0116 -0.0357 0.045" euler="0 0 4.3982" material="cup1"/>
        <geom name="cup1_wall8" type="box" size="0.0025 0.0147 0.045" pos="0.0116 -0.0357 0.045" euler="0 0 5.0265" material="cup1"/>
        <geom name="cup1_wall9" type="box" size="0.0025 0.0147 0.045" pos="0.0303 -0.022 0.045" euler="0 0 5.6549" material="cup1"/>
        <site name="cup1" pos="0 0 0.12" size="0.01" rgba="0 0.8 0 0.4"/>
      </body>
      <body name="cup2" pos="0 0.0 0">
        <geom name="cup2_bottom" type="cylinder" size="0.04 0.003" pos="0 0 0.003" material="cup2"/>
        <geom name="cup2_wall0" type="box" size="0.0025 0.0147 0.045" pos="0.0375 0 0.045" euler="0 0 0" material="cup2"/>
        <geom name="cup2_wall1" type="box" size="0.0025 0.0147 0.045" pos="0.0303 0.022 0.045" euler="0 0 0.6283" material="cup2"/>
        <geom name="cup2_wall2" type="box" size="0.0025 0.0147 0.045" pos="0.0116 0.0357 0.045" euler="0 0 1.2566" material="cup2"/>
        <geom name="cup2_wall3" type="box" size="0.0025 0.0147 0.045" pos="-0.0116 0.0357 0.045" euler="0 0 1.885" material="cup2"/>
        <geom name="cup2_wall4" type="box" size="0.0025 0.0147 0.045" pos="-0.0303 0.022 0.045" euler="0 0 2.5133" material="cup2"/>
        <geom name="cup2_wall5" type="box" size="0.0025 0.0147 0.045" pos="-0.0375 0 0.045" euler="0 0 3.1416" material="cup2"/>
        <geom name="cup2_wall6" type="box" size="0.0025 0.0147 0.045" pos="-0.0303 -0.022 0.045" euler="0 0 3.7699" material="cup2"/>
        <geom name="cup2_wall7" type="box" size="0.0025 0.0147 0.045" pos="-0.0116 -0.0357 0.045" euler="0 0 4.3982" material="cup2"/>
        <geom name="cup2_wall8" type="box" size="0.0025 0.0147 0.045" pos="0.0116 -0.0357 0.045" euler="0 0 5.0265" material="cup2"/>
        <geom name="cup2_wall9" type="box" size="0.0025 0.0147 0.045" pos="0.0303 -0.022 0.045" euler="0 0 5.6549" material="cup2"/>
        <site name="cup2" pos="0 0 0.12" size="0.01" rgba="0 0.8 0 0.4"/>
      </body>
      <body name="cup3" pos="0 0.2 0">
        <geom name="cup3_bottom" type="cylinder" size="0.04 0.003" pos="0 0 0.003" material="cup3"/>
        <geom name="cup3_wall0" type="box" size="0.0025 0.0147 0.045" pos="0.0375 0 0.045" euler="0 0 0" material="cup3"/>
        <geom name="cup3_wall1" type="box" size="0.0025 0.0147 0.045" pos="0.0303 0.022 0.045" euler="0 0 0.6283" material="cup3"/>
        <geom name="cup3_wall2" type="box" size="0.0025 0.0147 0.045" pos="0.0116 0.0357 0.045" euler="0 0 1.2566" material="cup3"/>
        <geom name="cup3_wall3" type="box" size="0.0025 0.0147 0.045" pos="-0.0116 0.0357 0.045" euler="0 0 1.885" material="cup3"/>
        <geom name="cup3_wall4" type="box" size="0.0025 0.0147 0.045" pos="-0.0303 0.022 0.045" euler="0 0 2.5133" material="cup3"/>
        <geom name="cup3_wall5" type="box" size="0.0025 0.0147 0.045" pos="-0.0375 0 0.045" euler="0 0 3.1416" material="cup3"/>
        <geom name="cup3_wall6" type="box" size="0.0025 0.0147 0.045" pos="-0.0303 -0.022 0.045" euler="0 0 3.7699" material="cup3"/>
        <geom name="cup3_wall7" type="box" size="0.0025 0.0147 0.045" pos="-0.0116 -0.0357 0.045" euler="0 0 4.3982" material="cup3"/>
        <geom name="cup3_wall8" type="box" size="0.0025 0.0147 0.045" pos="0.0116 -0.0357 0.045" euler="0 0 5.0265" material="cup3"/>
        <geom name="cup3_wall9" type="box" size="0.0025 0.0147 0.045" pos="0.0303 -0.022 0.045" euler="0 0 5.6549" material="cup3"/>
        <site name="cup3" pos="0 0 0.12" size="0.01" rgba="0 0.8 0 0.4"/>
      </body>
    </body>
  </worldbody>
</mujoco>
