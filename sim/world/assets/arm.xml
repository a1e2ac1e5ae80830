<!--
  A 6-DoF arm with UR5 kinematics (Universal Robots' published DH parameters) and a two-finger
  parallel gripper. One file for both MuJoCo (simulation) and Pinocchio (buildModelFromMJCF, kinematics).

  Frames: world x away from the viewer, y left, z up (the frame of the paper's Fig. 5.4). The shoulder
  link is turned 180 deg about z (on the child, not the root body: Pinocchio ignores the root's pose) so that the DH zero configuration stretches the arm along +x.
  DH: d1=0.089159, a2=-0.425, a3=-0.39225, d4=0.10915, d5=0.09465, d6=0.0823 m;
      alpha = (pi/2, 0, 0, pi/2, -pi/2, 0). Body i+1 sits at (a_i, 0, d_i) in body i, rotated Rx(alpha_i).
  Tool centre point: site "tcp" between the fingertips, z along the pointing direction of the gripper.
  Arm link geoms are visual only (contype 0); the palm and the finger pads collide.
-->
<mujoco model="ela_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002"/>

  <default>
    <default class="arm">
      <joint type="hinge" axis="0 0 1" range="-3.14159 3.14159" armature="0.1" damping="8"/>
      <geom type="capsule" contype="0" conaffinity="0" group="1" rgba="0.62 0.65 0.70 1"/>
      <position ctrlrange="-3.14159 3.14159" forcerange="-150 150"/>
      <default class="big_joint">
        <joint armature="0.5" damping="150"/>
        <position kp="3000" forcerange="-330 330"/>
      </default>
      <default class="wrist_joint">
        <joint armature="0.05" damping="8" range="-6.28318 6.28318"/>
        <position kp="300" forcerange="-54 54" ctrlrange="-6.28318 6.28318"/>
      </default>
    </default>
    <default class="gripper">
      <geom type="box" contype="1" conaffinity="1" condim="4" friction="1.5 0.02 0.002"
            solref="0.004 1" solimp="0.95 0.99 0.001" rgba="0.15 0.15 0.17 1" group="1"/>
      <joint type="slide" range="0 0.05" armature="0.01" damping="2"/>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0">
      <geom class="arm" type="cylinder" size="0.075 0.03" pos="0 0 0.03" mass="4.0"/>
      <body name="shoulder_link" quat="0 0 0 1" gravcomp="1">
        <joint name="shoulder_pan" class="big_joint"/>
        <geom class="arm" type="cylinder" size="0.06 0.045" pos="0 0 0.06" mass="3.7"/>
        <body name="upper_arm_link" pos="0 0 0.089159" quat="0.70710678118654757 0.70710678118654757 0 0" gravcomp="1">
          <joint name="shoulder_lift" class="big_joint"/>
          <geom class="arm" fromto="0 0 0.07 -0.425 0 0.07" size="0.05" mass="8.393"/>
          <body name="forearm_link" pos="-0.425 0 0" gravcomp="1">
            <joint name="elbow" class="big_joint"/>
            <geom class="arm" fromto="0 0 0.0 -0.39225 0 0.0" size="0.038" mass="2.275"/>
            <body name="wrist_1_link" pos="-0.39225 0 0" gravcomp="1">
              <joint name="wrist_1" class="wrist_joint"/>
              <geom class="arm" fromto="0 0 0 0 0 0.10915" size="0.035" mass="1.219"/>
              <body name="wrist_2_link" pos="0 0 0.10915" quat="0.70710678118654757 0.70710678118654757 0 0" gravcomp="1">
                <joint name="wrist_2" class="wrist_joint"/>
                <geom class="arm" fromto="0 0 0 0 0 0.09465" size="0.035" mass="1.219"/>
                <body name="wrist_3_link" pos="0 0 0.09465" quat="0.70710678118654757 -0.70710678118654757 0 0" gravcomp="1">
                  <joint name="wrist_3" class="wrist_joint"/>
                  <geom class="arm" type="cylinder" fromto="0 0 0 0 0 0.0823" size="0.032" mass="0.1879"/>
                  <body name="gripper" pos="0 0 0.0823" gravcomp="1">
                    <geom class="gripper" name="palm" size="0.02 0.066 0.02" pos="0 0 0.02" mass="0.3"/>
                    <site name="tcp" pos="0 0 0.085" size="0.006" rgba="1 0.2 0.2 1" group="2"/>
                    <!-- the wrist view: beside the palm, looking along the fingers (the approach axis) -->
                    <camera name="wrist" pos="0.07 0 -0.02" quat="0 1 0 0" fovy="80"/>
                    <body name="finger_left" pos="0 0 0.04" gravcomp="1">
                      <joint name="finger_left" class="gripper" axis="0 1 0"/>
                      <geom class="gripper" name="pad_left" size="0.012 0.006 0.03" pos="0 0.008 0.03" mass="0.05"/>
                    </body>
                    <body name="finger_right" pos="0 0 0.04" gravcomp="1">
                      <joint name="finger_right" class="gripper" axis="0 -1 0"/>
                      <geom class="gripper" name="pad_right" size="0.012 0.006 0.03" pos="0 -0.008 0.03" mass="0.05"/>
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
    <exclude body1="finger_left" body2="finger_right"/>
  </contact>

  <equality>
    <joint name="finger_coupling" joint1="finger_right" joint2="finger_left" polycoef="0 1 0 0 0"
           solref="0.005 1"/>
  </equality>

  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan" class="big_joint"/>
    <position name="shoulder_lift" joint="shoulder_lift" class="big_joint"/>
    <position name="elbow" joint="elbow" class="big_joint"/>
    <position name="wrist_1" joint="wrist_1" class="wrist_joint"/>
    <position name="wrist_2" joint="wrist_2" class="wrist_joint"/>
    <position name="wrist_3" joint="wrist_3" class="wrist_joint"/>
    <!-- ctrlrange below 0 (the joint stops at 0): Arm.close squeezes by aiming past closed -->
    <position name="gripper" joint="finger_left" kp="300" ctrlrange="-0.03 0.05" forcerange="-25 25"/>
  </actuator>
</mujoco>
