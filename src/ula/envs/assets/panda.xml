<!--
  Franka Emika Panda, 7-DoF arm + Franka Hand, written for ula.

  Kinematics follow Franka's published modified-DH parameters (joint zero positions, axes and link offsets are
  the real arm's). Joint ranges, joint velocity limits (actuator ctrlrange) and joint torque limits
  (forcerange) are Franka's published figures. Collision geometry is primitive (capsules / boxes) and the link
  masses are approximate: the arm is velocity-servoed with gravity compensation, so dynamics only matter for
  contact forces.

  Actuation: one `intvelocity` actuator per joint. ctrl is the commanded joint velocity (rad/s); the actuator
  integrates it into a position set-point clamped to the joint range (actrange), which a stiff PD servo tracks,
  as a joint-velocity interface of a real arm does. At every control step ula keeps the set-point where the
  servo's force is within its limit (anti-wind-up) and moves it to the joint when the joint's command turns
  zero (brake on release): ula.envs.robot.Servo. The wrist's servos (joints 5-7) are softer than the others
  (kp 500, kv 50): with kv 200 a 0.06 rad/s tracking error already met the wrist's 12 N m limit, and a saturated
  servo, which the implicit integrator no longer damps, chattered between +12 and -12 N m and let the hand
  dip below the workspace floor. The gripper is a separate position actuator
  (0 = closed, 0.04 m = open per finger), coupled by an equality constraint.
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast" timestep="0.004"/>
  <default>
    <default class="panda">
      <joint armature="0.1" damping="1" frictionloss="0"/>
      <geom type="capsule" rgba="0.92 0.92 0.95 1" contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001"
            solref="0.008 1" solimp="0.99 0.999 0.0005"/>
      <default class="finger">
        <geom type="box" rgba="0.2 0.2 0.2 1" friction="1.5 0.005 0.0001" condim="4"/>
      </default>
    </default>
    <!-- Rigid contacts for the arm's links and fingers and for the surfaces under them (the table, the floor):
         the stiffest time constant MuJoCo allows at this time step (2 steps) and an impedance near 1, so that a
         hand pressed down sinks millimetres into the table rather than centimetres. -->
    <default class="surface">
      <geom solref="0.008 1" solimp="0.99 0.999 0.0005"/>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <geom name="link0" type="cylinder" size="0.07 0.07" pos="-0.04 0 0.07" mass="3.0"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom name="link1" fromto="0 0 -0.19 0 0 -0.03" size="0.06" mass="4.97"/>
        <body name="link2" quat="1 -1 0 0" gravcomp="1">
          <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom name="link2" fromto="0 0 0 0 -0.19 0" size="0.06" mass="0.65"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0" gravcomp="1">
            <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
            <geom name="link3" fromto="0 0 -0.12 0 0 -0.02" size="0.055" mass="3.23"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0" gravcomp="1">
              <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom name="link4" fromto="0 0 0 -0.0825 0.11 0" size="0.055" mass="3.59"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0" gravcomp="1">
                <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom name="link5" fromto="0 0.03 -0.25 0 0.03 -0.08" size="0.045" mass="1.23"/>
                <body name="link6" quat="1 1 0 0" gravcomp="1">
                  <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom name="link6" fromto="0 0 0 0.088 0 0" size="0.045" mass="1.67"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0" gravcomp="1">
                    <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom name="link7" fromto="0 0 -0.01 0 0 0.07" size="0.04" mass="0.74"/>
                    <site name="flange" pos="0 0 0.107" size="0.005" rgba="1 0 0 0"/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834" gravcomp="1">
                      <geom name="hand" type="box" size="0.025 0.095 0.03" pos="0 0 0.03" mass="0.73"
                            rgba="0.92 0.92 0.95 1"/>
                      <site name="ee" pos="0 0 0.1034" size="0.008" rgba="1 0.3 0.3 0.6" group="2"/>
                      <body name="left_finger" pos="0 0 0.0584" gravcomp="1">
                        <joint name="finger_joint1" type="slide" axis="0 1 0" range="0 0.04" damping="10"
                               armature="0.01"/>
                        <geom name="left_finger" class="finger" size="0.011 0.01 0.025" pos="0 0.01 0.025"
                              mass="0.015"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584" gravcomp="1">
                        <joint name="finger_joint2" type="slide" axis="0 -1 0" range="0 0.04" damping="10"
                               armature="0.01"/>
                        <geom name="right_finger" class="finger" size="0.011 0.01 0.025" pos="0 -0.01 0.025"
                              mass="0.015"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="link0" body2="link1"/>
    <exclude body1="link1" body2="link2"/>
    <exclude body1="link2" body2="link3"/>
    <exclude body1="link3" body2="link4"/>
    <exclude body1="link4" body2="link5"/>
    <exclude body1="link5" body2="link6"/>
    <exclude body1="link6" body2="link7"/>
    <exclude body1="link5" body2="link7"/>
    <exclude body1="link7" body2="hand"/>
    <exclude body1="link6" body2="hand"/>
    <exclude body1="hand" body2="left_finger"/>
    <exclude body1="hand" body2="right_finger"/>
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>

  <equality>
    <joint joint1="finger_joint1" joint2="finger_joint2" solimp="0.95 0.99 0.001" solref="0.005 1"/>
  </equality>

  <actuator>
    <intvelocity name="joint1" joint="joint1" kp="4500" kv="450" ctrlrange="-2.175 2.175"
                 actrange="-2.8973 2.8973" forcerange="-87 87"/>
    <intvelocity name="joint2" joint="joint2" kp="4500" kv="450" ctrlrange="-2.175 2.175"
                 actrange="-1.7628 1.7628" forcerange="-87 87"/>
    <intvelocity name="joint3" joint="joint3" kp="3500" kv="350" ctrlrange="-2.175 2.175"
                 actrange="-2.8973 2.8973" forcerange="-87 87"/>
    <intvelocity name="joint4" joint="joint4" kp="3500" kv="350" ctrlrange="-2.175 2.175"
                 actrange="-3.0718 -0.0698" forcerange="-87 87"/>
    <intvelocity name="joint5" joint="joint5" kp="500" kv="50" ctrlrange="-2.61 2.61"
                 actrange="-2.8973 2.8973" forcerange="-12 12"/>
    <intvelocity name="joint6" joint="joint6" kp="500" kv="50" ctrlrange="-2.61 2.61"
                 actrange="-0.0175 3.7525" forcerange="-12 12"/>
    <intvelocity name="joint7" joint="joint7" kp="500" kv="50" ctrlrange="-2.61 2.61"
                 actrange="-2.8973 2.8973" forcerange="-12 12"/>
    <position name="gripper" joint="finger_joint1" kp="300" kv="20" ctrlrange="0 0.04" forcerange="-70 70"/>
  </actuator>
</mujoco>
