<!--
  Pouring: a Panda holding a cup, and a bowl on the table. The cup is a free body held in the hand by a weld
  equality ("grasp"): a soft constraint, so the cup stays a physical body (gravity, contacts with the table
  and the bowl) that follows the hand. Cup-hand and cup-finger contacts are excluded, so the gripper command
  neither drops nor squeezes the cup. The bowl's placement (x, y) is set per episode by the environment (see
  docs/environments.md).
-->
<mujoco model="pouring">
  <include file="panda.xml"/>
  <option timestep="0.004"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.3 0.25" rgb2="0.4 0.35 0.3" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="6 6"/>
    <material name="cup" rgba="0.2 0.45 0.8 1"/>
    <material name="bowl" rgba="0.85 0.85 0.8 1"/>
  </asset>
  <worldbody>
    <light pos="0.5 0 2" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="1.6 -1.1 1.1" xyaxes="0.57 0.82 0 -0.35 0.25 0.9"/>
    <geom name="table" class="surface" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" material="table"/>
    <!-- Bowl: 8 cm outer radius, 5 cm tall, 6 mm walls; origin at the centre of its base. -->
    <body name="bowl" pos="0.55 0 0">
      <geom name="bowl_bottom" type="cylinder" size="0.08 0.003" pos="0 0 0.003" material="bowl"/>
      <geom name="bowl_wall0" type="box" size="0.003 0.0183 0.025" pos="0.077 0 0.025" euler="0 0 0" material="bowl"/>
      <geom name="bowl_wall1" type="box" size="0.003 0.0183 0.025" pos="0.0711 0.0295 0.025" euler="0 0 0.3927" material="bowl"/>
      <geom name="bowl_wall2" type="box" size="0.003 0.0183 0.025" pos="0.0544 0.0544 0.025" euler="0 0 0.7854" material="bowl"/>
      <geom name="bowl_wall3" type="box" size="0.003 0.0183 0.025" pos="0.0295 0.0711 0.025" euler="0 0 1.1781" material="bowl"/>
      <geom name="bowl_wall4" type="box" size="0.003 0.0183 0.025" pos="0 0.077 0.025" euler="0 0 1.5708" material="bowl"/>
      <geom name="bowl_wall5" type="box" size="0.003 0.0183 0.025" pos="-0.0295 0.0711 0.025" euler="0 0 1.9635" material="bowl"/>
      <geom name="bowl_wall6" type="box" size="0.003 0.0183 0.025" pos="-0.0544 0.0544 0.025" euler="0 0 2.3562" material="bowl"/>
      <geom name="bowl_wall7" type="box" size="0.003 0.0183 0.025" pos="-0.0711 0.0295 0.025" euler="0 0 2.7489" material="bowl"/>
      <geom name="bowl_wall8" type="box" size="0.003 0.0183 0.025" pos="-0.077 0 0.025" euler="0 0 3.1416" material="bowl"/>
      <geom name="bowl_wall9" type="box" size="0.003 0.0183 0.025" pos="-0.0711 -0.0295 0.025" euler="0 0 3.5343" material="bowl"/>
      <geom name="bowl_wall10" type="box" size="0.003 0.0183 0.025" pos="-0.0544 -0.0544 0.025" euler="0 0 3.927" material="bowl"/>
      <geom name="bowl_wall11" type="box" size="0.003 0.0183 0.025" pos="-0.0295 -0.0711 0.025" euler="0 0 4.3197" material="bowl"/>
      <geom name="bowl_wall12" type="box" size="0.003 0.0183 0.025" pos="0 -0.077 0.025" euler="0 0 4.7124" material="bowl"/>
      <geom name="bowl_wall13" type="box" size="0.003 0.0183 0.025" pos="0.0295 -0.0711 0.025" euler="0 0 5.1051" material="bowl"/>
      <geom name="bowl_wall14" type="box" size="0.003 0.0183 0.025" pos="0.0544 -0.0544 0.025" euler="0 0 5.4978" material="bowl"/>
      <geom name="bowl_wall15" type="box" size="0.003 0.0183 0.025" pos="0.0711 -0.0295 0.025" euler="0 0 5.8905" material="bowl"/>
      <site name="bowl" pos="0 0 0.05" size="0.01" rgba="0 0.8 0 0.4"/>
    </body>
    <!-- Cup: 3.5 cm outer radius, 10 cm tall, 4 mm walls, ~0.12 kg; origin at the centre of its base, z up
         along its axis. Its default pose is the held pose at robot.HOME_Q. -->
    <body name="cup" pos="0.42 0 0.13">
      <freejoint name="cup"/>
      <geom name="cup_bottom" type="cylinder" size="0.035 0.003" pos="0 0 0.003" material="cup"/>
      <geom name="cup_wall0" type="box" size="0.002 0.0127 0.05" pos="0.033 0 0.05" euler="0 0 0" material="cup"/>
      <geom name="cup_wall1" type="box" size="0.002 0.0127 0.05" pos="0.0267 0.0194 0.05" euler="0 0 0.6283" material="cup"/>
      <geom name="cup_wall2" type="box" size="0.002 0.0127 0.05" pos="0.0102 0.0314 0.05" euler="0 0 1.2566" material="cup"/>
      <geom name="cup_wall3" type="box" size="0.002 0.0127 0.05" pos="-0.0102 0.0314 0.05" euler="0 0 1.885" material="cup"/>
      <geom name="cup_wall4" type="box" size="0.002 0.0127 0.05" pos="-0.0267 0.0194 0.05" euler="0 0 2.5133" material="cup"/>
      <geom name="cup_wall5" type="box" size="0.002 0.0127 0.05" pos="-0.033 0 0.05" euler="0 0 3.1416" material="cup"/>
      <geom name="cup_wall6" type="box" size="0.002 0.0127 0.05" pos="-0.0267 -0.0194 0.05" euler="0 0 3.7699" material="cup"/>
      <geom name="cup_wall7" type="box" size="0.002 0.0127 0.05" pos="-0.0102 -0.0314 0.05" euler="0 0 4.3982" material="cup"/>
      <geom name="cup_wall8" type="box" size="0.002 0.0127 0.05" pos="0.0102 -0.0314 0.05" euler="0 0 5.0265" material="cup"/>
      <geom name="cup_wall9" type="box" size="0.002 0.0127 0.05" pos="0.0267 -0.0194 0.05" euler="0 0 5.6549" material="cup"/>
      <site name="cup_base" pos="0 0 0" size="0.006" rgba="1 1 0 0.4"/>
      <site name="cup_mouth" pos="0 0 0.1" size="0.01" rgba="0 0.8 0 0.4"/>
    </body>
  </worldbody>
  <contact>
    <exclude body1="hand" body2="cup"/>
    <exclude body1="left_finger" body2="cup"/>
    <exclude body1="right_finger" body2="cup"/>
  </contact>
  <equality>
    <!-- The cup's base 17.34 cm along the hand's z axis (its mouth 3 cm beyond the fingertip centre), the cup
         upside-down relative to the hand (the hand points down, the cup stands up). -->
    <weld name="grasp" body1="hand" body2="cup" relpose="0 0 0.1734 0 1 0 0" solref="0.01 1"/>
  </equality>
</mujoco>
