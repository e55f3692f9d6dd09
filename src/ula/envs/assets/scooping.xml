<!--
  Scooping: a Panda on a table and a box with a hinged lid. The lid's hinge runs along the box's back top edge;
  the lid (with a 3.5 cm lip overhanging the front) swings up from 0 (closed) to 1.9 rad. The hinge is stiff
  (friction loss above the lid's gravity torque), so the lid stays at whatever angle it is left. The box's
  placement (x, y, yaw) is set per episode by the environment (see docs/environments.md).
-->
<mujoco model="scooping">
  <include file="panda.xml"/>
  <option timestep="0.004"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.3 0.25" rgb2="0.4 0.35 0.3" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="6 6"/>
    <material name="box" rgba="0.45 0.55 0.4 1"/>
    <material name="lid" rgba="0.6 0.7 0.5 1"/>
  </asset>
  <worldbody>
    <light pos="0.5 0 2" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="1.6 -1.1 1.1" xyaxes="0.57 0.82 0 -0.35 0.25 0.9"/>
    <geom name="table" class="surface" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" material="table"/>
    <!-- Box: 0.20 m deep, 0.26 m wide, 0.10 m tall, 6 mm walls; origin at the centre of the front face's base. -->
    <body name="box" pos="0.54 0 0">
      <geom name="box_bottom" type="box" size="0.1 0.13 0.003" pos="0.1 0 0.003" material="box"/>
      <geom name="box_front" type="box" size="0.003 0.13 0.05" pos="0.003 0 0.05" material="box"/>
      <geom name="box_back" type="box" size="0.003 0.13 0.05" pos="0.197 0 0.05" material="box"/>
      <geom name="box_left" type="box" size="0.1 0.003 0.05" pos="0.1 0.127 0.05" material="box"/>
      <geom name="box_right" type="box" size="0.1 0.003 0.05" pos="0.1 -0.127 0.05" material="box"/>
      <!-- Lid frame: on the hinge line, the lid extending toward the robot (-x). -->
      <body name="lid" pos="0.2 0 0.105">
        <!-- Friction loss 0.4 N m against a gravity torque of at most 0.17 N m; the stiff friction solver
             settings (0.008 s, the stiffest a 4 ms step allows) keep the lid from creeping shut
             (< 2 mrad in 5 s). The joint limits are stiff too (MuJoCo's default let a pressing hand sink the closed
             lid 0.15 rad into its box). -->
        <joint name="lid" type="hinge" axis="0 1 0" range="0 1.9" damping="0.05" frictionloss="0.4"
               solreffriction="0.008 1" solimpfriction="0.998 0.9995 0.001"
               solreflimit="0.008 1" solimplimit="0.99 0.999 0.001" armature="0.002"/>
        <geom name="lid" type="box" size="0.1175 0.135 0.005" pos="-0.1175 0 0" material="lid" mass="0.15"/>
        <site name="lid_edge" pos="-0.235 0 0" size="0.01" rgba="0 0.8 0 0.4"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <!-- The lid rests on the walls through its joint limit, not through contacts. -->
    <exclude body1="box" body2="lid"/>
  </contact>
</mujoco>
