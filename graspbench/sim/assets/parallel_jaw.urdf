<?xml version="1.0"?>
<!--
  graspbench parallel-jaw gripper (free-floating; moved by a fixed constraint in code).

  Frame: the base-link origin is the tool centre point (TCP), midway between the two
  fingertips at their lowest point. +z points from the fingertips up to the palm, +x is
  the closing axis. Each finger joint value q (metres) is the distance from the TCP to that
  finger's inner pad face, so the opening between the pads is q_left + q_right, at most
  2 x 0.0425 = 0.085 m. Fingers are 0.05 m long (the grasp depth), 0.02 m wide, 0.01 m thick.
  Friction and closing force are set in graspbench/sim/gripper.py.
-->
<robot name="graspbench_parallel_jaw">
  <material name="palm_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="finger_black"><color rgba="0.1 0.1 0.1 1"/></material>

  <link name="palm">
    <inertial>
      <origin xyz="0 0 0.06"/>
      <mass value="0.5"/>
      <inertia ixx="2.9e-4" ixy="0" ixz="0" iyy="6.2e-4" iyz="0" izz="6.3e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06"/>
      <geometry><box size="0.12 0.025 0.02"/></geometry>
      <material name="palm_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.06"/>
      <geometry><box size="0.12 0.025 0.02"/></geometry>
    </collision>
  </link>

  <link name="left_finger">
    <inertial>
      <origin xyz="0.005 0 0.025"/>
      <mass value="0.05"/>
      <inertia ixx="1.2e-5" ixy="0" ixz="0" iyy="1.1e-5" iyz="0" izz="2.1e-6"/>
    </inertial>
    <visual>
      <origin xyz="0.005 0 0.025"/>
      <geometry><box size="0.01 0.02 0.05"/></geometry>
      <material name="finger_black"/>
    </visual>
    <collision>
      <origin xyz="0.005 0 0.025"/>
      <geometry><box size="0.01 0.02 0.05"/></geometry>
    </collision>
  </link>

  <link name="right_finger">
    <inertial>
      <origin xyz="-0.005 0 0.025"/>
      <mass value="0.05"/>
      <inertia ixx="1.2e-5" ixy="0" ixz="0" iyy="1.1e-5" iyz="0" izz="2.1e-6"/>
    </inertial>
    <visual>
      <origin xyz="-0.005 0 0.025"/>
      <geometry><box size="0.01 0.02 0.05"/></geometry>
      <material name="finger_black"/>
    </visual>
    <collision>
      <origin xyz="-0.005 0 0.025"/>
      <geometry><box size="0.01 0.02 0.05"/></geometry>
    </collision>
  </link>

  <joint name="left_finger_joint" type="prismatic">
    <parent link="palm"/>
    <child link="left_finger"/>
    <origin xyz="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.0425" effort="40" velocity="0.5"/>
  </joint>

  <joint name="right_finger_joint" type="prismatic">
    <parent link="palm"/>
    <child link="right_finger"/>
    <origin xyz="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.0" upper="0.0425" effort="40" velocity="0.5"/>
  </joint>
</robot>
