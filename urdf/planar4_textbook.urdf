<?xml version="1.0"?>
<!-- Negative control G2 (shared THEORY section 1) for the planar 4-joint arm of Secara: the textbook
     convention, with J1 at the base origin, revolute joints about +z (angles relative and
     counter-clockwise-positive, the first from +x), links l1..l4 of length 2 along their local +x,
     M_E at the distal end of l4 and a straight tool l5 of length 1 to M_R. Units: metres, radians. -->
<robot name="secara_planar4_textbook">
  <link name="world"/>
  <joint name="base_fixed" type="fixed">
    <parent link="world"/>
    <child link="link0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="link0"/>
  <joint name="J1" type="revolute">
    <parent link="link0"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="100" velocity="10"/>
  </joint>
  <link name="link1">
    <visual>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <geometry><box size="2.0 0.12 0.05"/></geometry>
      <material name="link_orange"><color rgba="0.95 0.55 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.108" length="0.08"/></geometry>
      <material name="joint_grey"><color rgba="0.25 0.25 0.28 1"/></material>
    </visual>
    <inertial>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.34" iyz="0" izz="0.34"/>
    </inertial>
  </link>
  <joint name="J2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="100" velocity="10"/>
  </joint>
  <link name="link2">
    <visual>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <geometry><box size="2.0 0.12 0.05"/></geometry>
      <material name="link_orange"><color rgba="0.95 0.55 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.108" length="0.08"/></geometry>
      <material name="joint_grey"><color rgba="0.25 0.25 0.28 1"/></material>
    </visual>
    <inertial>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.34" iyz="0" izz="0.34"/>
    </inertial>
  </link>
  <joint name="J3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="100" velocity="10"/>
  </joint>
  <link name="link3">
    <visual>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <geometry><box size="2.0 0.12 0.05"/></geometry>
      <material name="link_orange"><color rgba="0.95 0.55 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.108" length="0.08"/></geometry>
      <material name="joint_grey"><color rgba="0.25 0.25 0.28 1"/></material>
    </visual>
    <inertial>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.34" iyz="0" izz="0.34"/>
    </inertial>
  </link>
  <joint name="J4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="100" velocity="10"/>
  </joint>
  <link name="link4">
    <visual>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <geometry><box size="2.0 0.12 0.05"/></geometry>
      <material name="link_orange"><color rgba="0.95 0.55 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.108" length="0.08"/></geometry>
      <material name="joint_grey"><color rgba="0.25 0.25 0.28 1"/></material>
    </visual>
    <inertial>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.34" iyz="0" izz="0.34"/>
    </inertial>
  </link>
  <joint name="M_E" type="fixed">
    <parent link="link4"/>
    <child link="tool"/>
    <origin xyz="2 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool">
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.06 0.05"/></geometry>
      <material name="tool_blue"><color rgba="0.2 0.45 0.85 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.054" length="0.08"/></geometry>
      <material name="joint_grey"><color rgba="0.25 0.25 0.28 1"/></material>
    </visual>
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.34" iyz="0" izz="0.34"/>
    </inertial>
  </link>
  <joint name="tool_tip" type="fixed">
    <parent link="tool"/>
    <child link="M_R"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
  </joint>
  <link name="M_R"/>
</robot>
