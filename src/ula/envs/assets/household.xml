<!--
  Household: the multi-object task of the user study (docs/environments.md). A Panda at the world origin on a
  table; the user sits at the table's -y edge, beside the robot's base ("toward the user" is toward -y). On the
  table: two light clutter cubes in the bowl's path toward the user, a bowl that slides on the table, a cup
  standing upright, and a static open bin. Clutter, bowl and cup are free bodies; their start spots (and the
  bin's) are set per episode by the environment.

  The cup is picked up by a weld equality ("grasp", inactive at reset) that the environment switches on when the
  gripper is commanded closed with the cup's grasp site between the fingers, and off when it is commanded open
  (envs/household.py). The fingers and the hand collide with the cup: an open hand can knock it over.
-->
<mujoco model="household">
  <include file="panda.xml"/>
  <option timestep="0.004"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.3 0.25" rgb2="0.4 0.35 0.3" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="5 5"/>
    <material name="clutter1" rgba="0.9 0.6 0.1 1"/>
    <material name="clutter2" rgba="0.5 0.3 0.7 1"/>
    <material name="cup" rgba="0.2 0.45 0.8 1"/>
    <material name="bowl" rgba="0.85 0.85 0.8 1"/>
    <material name="bin" rgba="0.3 0.5 0.3 1"/>
    <material name="user" rgba="0.9 0.2 0.2 0.35"/>
  </asset>
  <worldbody>
    <light pos="0.4 0 2" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="1.6 -1.1 1.1" xyaxes="0.57 0.82 0 -0.35 0.25 0.9"/>
    <!-- Table top z = 0: x from -0.25 to 0.95 m, y from -0.55 (the user's edge) to 0.55 m. -->
    <geom name="table" class="surface" type="box" size="0.6 0.55 0.02" pos="0.35 0 -0.02" material="table"/>
    <geom name="floor" class="surface" type="plane" size="3 3 0.1" pos="0 0 -1" rgba="0.3 0.3 0.3 1"/>
    <!-- The user's edge of the table (visual only). -->
    <site name="user_edge" type="box" size="0.6 0.005 0.0005" pos="0.35 -0.545 0.0005" material="user"/>
    <!-- Clutter: 5 cm cubes, 0.1 kg. -->
    <body name="clutter1" pos="0.45 -0.2 0.025">
      <freejoint name="clutter1"/>
      <geom name="clutter1" type="box" size="0.025 0.025 0.025" mass="0.1" friction="0.6 0.005 0.0001" material="clutter1"/>
      <site name="clutter1" pos="0 0 0" size="0.005" rgba="0 0.8 0 0.4"/>
    </body>
    <body name="clutter2" pos="0.55 -0.2 0.025">
      <freejoint name="clutter2"/>
      <geom name="clutter2" type="box" size="0.025 0.025 0.025" mass="0.1" friction="0.6 0.005 0.0001" material="clutter2"/>
      <site name="clutter2" pos="0 0 0" size="0.005" rgba="0 0.8 0 0.4"/>
    </body>
    <!-- Bowl: 8 cm outer radius, 5 cm tall, 6 mm walls, 0.3 kg; origin at the centre of its base. It rests on a
         square plate (box-on-box contacts keep it flat) and slides with friction 0.5: it moves while pulled and
         stops when let go. -->
    <body name="bowl" pos="0.56 0 0">
      <freejoint name="bowl"/>
      <geom name="bowl_plate" type="box" size="0.055 0.055 0.003" pos="0 0 0.003" mass="0.15" friction="0.5 0.005 0.0001" material="bowl"/>
      <geom name="bowl_bottom" type="cylinder" size="0.08 0.003" pos="0 0 0.003" contype="0" conaffinity="0" mass="0" material="bowl"/>
      <geom name="bowl_wall0" type="box" size="0.003 0.0183 0.022" pos="0.0770 0.0000 0.028" euler="0 0 0.0000" mass="0.01" material="bowl"/>
      <geom name="bowl_wall1" type="box" size="0.003 0.0183 0.022" pos="0.0711 0.0295 0.028" euler="0 0 0.3927" mass="0.01" material="bowl"/>
      <geom name="bowl_wall2" type="box" size="0.003 0.0183 0.022" pos="0.0544 0.0544 0.028" euler="0 0 0.7854" mass="0.01" material="bowl"/>
      <geom name="bowl_wall3" type="box" size="0.003 0.0183 0.022" pos="0.0295 0.0711 0.028" euler="0 0 1.1781" mass="0.01" material="bowl"/>
      <geom name="bowl_wall4" type="box" size="0.003 0.0183 0.022" pos="0.0000 0.0770 0.028" euler="0 0 1.5708" mass="0.01" material="bowl"/>
      <geom name="bowl_wall5" type="box" size="0.003 0.0183 0.022" pos="-0.0295 0.0711 0.028" euler="0 0 1.9635" mass="0.01" material="bowl"/>
      <geom name="bowl_wall6" type="box" size="0.003 0.0183 0.022" pos="-0.0544 0.0544 0.028" euler="0 0 2.3562" mass="0.01" material="bowl"/>
      <geom name="bowl_wall7" type="box" size="0.003 0.0183 0.022" pos="-0.0711 0.0295 0.028" euler="0 0 2.7489" mass="0.01" material="bowl"/>
      <geom name="bowl_wall8" type="box" size="0.003 0.0183 0.022" pos="-0.0770 0.0000 0.028" euler="0 0 3.1416" mass="0.01" material="bowl"/>
      <geom name="bowl_wall9" type="box" size="0.003 0.0183 0.022" pos="-0.0711 -0.0295 0.028" euler="0 0 3.5343" mass="0.01" material="bowl"/>
      <geom name="bowl_wall10" type="box" size="0.003 0.0183 0.022" pos="-0.0544 -0.0544 0.028" euler="0 0 3.9270" mass="0.01" material="bowl"/>
      <geom name="bowl_wall11" type="box" size="0.003 0.0183 0.022" pos="-0.0295 -0.0711 0.028" euler="0 0 4.3197" mass="0.01" material="bowl"/>
      <geom name="bowl_wall12" type="box" size="0.003 0.0183 0.022" pos="-0.0000 -0.0770 0.028" euler="0 0 4.7124" mass="0.01" material="bowl"/>
      <geom name="bowl_wall13" type="box" size="0.003 0.0183 0.022" pos="0.0295 -0.0711 0.028" euler="0 0 5.1051" mass="0.01" material="bowl"/>
      <geom name="bowl_wall14" type="box" size="0.003 0.0183 0.022" pos="0.0544 -0.0544 0.028" euler="0 0 5.4978" mass="0.01" material="bowl"/>
      <geom name="bowl_wall15" type="box" size="0.003 0.0183 0.022" pos="0.0711 -0.0295 0.028" euler="0 0 5.8905" mass="0.01" material="bowl"/>
      <site name="bowl" pos="0 0 0.05" size="0.01" rgba="0 0.8 0 0.4"/>
    </body>
    <!-- Cup: 3.5 cm outer radius, 10 cm tall, 4 mm walls, ~0.12 kg; origin at the centre of its base, z up along
         its axis. The grasp site is on the axis 6 cm up: with the hand above the cup and pointing down, the
         fingertip centre there puts the open fingers astride the cup, 5 mm clear of its wall. -->
    <body name="cup" pos="0.5 0.2 0">
      <freejoint name="cup"/>
      <geom name="cup_plate" type="box" size="0.024 0.024 0.002" pos="0 0 0.002" mass="0.02" material="cup"/>
      <geom name="cup_bottom" type="cylinder" size="0.035 0.002" pos="0 0 0.002" contype="0" conaffinity="0" mass="0" material="cup"/>
      <geom name="cup_wall0" type="box" size="0.002 0.0127 0.048" pos="0.0330 0.0000 0.052" euler="0 0 0.0000" mass="0.01" material="cup"/>
      <geom name="cup_wall1" type="box" size="0.002 0.0127 0.048" pos="0.0267 0.0194 0.052" euler="0 0 0.6283" mass="0.01" material="cup"/>
      <geom name="cup_wall2" type="box" size="0.002 0.0127 0.048" pos="0.0102 0.0314 0.052" euler="0 0 1.2566" mass="0.01" material="cup"/>
      <geom name="cup_wall3" type="box" size="0.002 0.0127 0.048" pos="-0.0102 0.0314 0.052" euler="0 0 1.8850" mass="0.01" material="cup"/>
      <geom name="cup_wall4" type="box" size="0.002 0.0127 0.048" pos="-0.0267 0.0194 0.052" euler="0 0 2.5133" mass="0.01" material="cup"/>
      <geom name="cup_wall5" type="box" size="0.002 0.0127 0.048" pos="-0.0330 0.0000 0.052" euler="0 0 3.1416" mass="0.01" material="cup"/>
      <geom name="cup_wall6" type="box" size="0.002 0.0127 0.048" pos="-0.0267 -0.0194 0.052" euler="0 0 3.7699" mass="0.01" material="cup"/>
      <geom name="cup_wall7" type="box" size="0.002 0.0127 0.048" pos="-0.0102 -0.0314 0.052" euler="0 0 4.3982" mass="0.01" material="cup"/>
      <geom name="cup_wall8" type="box" size="0.002 0.0127 0.048" pos="0.0102 -0.0314 0.052" euler="0 0 5.0265" mass="0.01" material="cup"/>
      <geom name="cup_wall9" type="box" size="0.002 0.0127 0.048" pos="0.0267 -0.0194 0.052" euler="0 0 5.6549" mass="0.01" material="cup"/>
      <site name="cup_base" pos="0 0 0" size="0.006" rgba="1 1 0 0.4"/>
      <site name="cup_grasp" pos="0 0 0.06" size="0.006" rgba="1 0.3 0 0.4"/>
      <site name="cup_mouth" pos="0 0 0.1" size="0.01" rgba="0 0.8 0 0.4"/>
    </body>
    <!-- Bin: open box, 0.2 x 0.2 m outside, 8 cm tall, 1 cm walls; static, moved by the placement. -->
    <body name="bin" pos="0.32 0.38 0">
      <geom name="bin_floor" type="box" size="0.1 0.1 0.004" pos="0 0 0.004" material="bin"/>
      <geom name="bin_wall0" type="box" size="0.1 0.005 0.04" pos="0 0.095 0.04" material="bin"/>
      <geom name="bin_wall1" type="box" size="0.1 0.005 0.04" pos="0 -0.095 0.04" material="bin"/>
      <geom name="bin_wall2" type="box" size="0.005 0.09 0.04" pos="0.095 0 0.04" material="bin"/>
      <geom name="bin_wall3" type="box" size="0.005 0.09 0.04" pos="-0.095 0 0.04" material="bin"/>
      <site name="bin" pos="0 0 0.08" size="0.01" rgba="0 0.8 0 0.4"/>
    </body>
  </worldbody>
  <equality>
    <!-- Switched on and off by the environment, which writes the hand-to-cup pose of the moment into relpose. -->
    <weld name="grasp" body1="hand" body2="cup" relpose="0 0 0.1634 0 1 0 0" solref="0.01 1" active="false"/>
  </equality>
</mujoco>
