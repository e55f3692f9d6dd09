<!--
  Pushing: a Panda on a table and a ball. The ball (3 cm radius, 0.1 kg) rolls freely on a free joint with
  rolling friction, so a push moves it a few centimetres to decimetres rather than off the table. A floor
  1 m below the table top catches a ball pushed off. The three goal locations are drawn as translucent discs
  (visual only). The ball's start spot is set per episode by the environment (see docs/environments.md).
-->
<mujoco model="pushing">
  <include file="panda.xml"/>
  <option timestep="0.004"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.3 0.25" rgb2="0.4 0.35 0.3" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="6 6"/>
    <material name="ball" rgba="0.85 0.3 0.2 1"/>
    <material name="goal" rgba="0.2 0.8 0.3 0.35"/>
  </asset>
  <worldbody>
    <light pos="0.5 0 2" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="1.6 -1.1 1.1" xyaxes="0.57 0.82 0 -0.35 0.25 0.9"/>
    <geom name="table" class="surface" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" material="table"/>
    <geom name="floor" class="surface" type="plane" size="3 3 0.1" pos="0 0 -1" rgba="0.3 0.3 0.3 1"/>
    <site name="goal1" type="cylinder" size="0.03 0.0005" pos="0.68 0 0.0005" material="goal"/>
    <site name="goal2" type="cylinder" size="0.03 0.0005" pos="0.52 0.24 0.0005" material="goal"/>
    <site name="goal3" type="cylinder" size="0.03 0.0005" pos="0.52 -0.24 0.0005" material="goal"/>
    <body name="ball" pos="0.5 0 0.03">
      <freejoint name="ball"/>
      <geom name="ball" type="sphere" size="0.03" mass="0.1" material="ball" condim="6"
            friction="0.8 0.005 0.005"/>
      <site name="ball" pos="0 0 0" size="0.005" rgba="0 0.8 0 0.4"/>
    </body>
  </worldbody>
</mujoco>
