<?xml version="1.0"?>
<!-- A 4-joint planar arm for examples/own_urdf_reach.py: revolute joints about z, 0.25 m links along x
     at a height of 0.1 m, cylinder collision geometry (radius 0.03 m), a base post, and a "tip" frame.
     Masses and inertias are plausible aluminium-tube values (0.5 kg per link). -->
<robot name="reacher4">
  <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
  <link name="base">
    <inertial><origin xyz="0 0 0.05"/><mass value="2.0"/><inertia ixx="0.005" iyy="0.005" izz="0.004" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.05" length="0.08"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.05" length="0.08"/></geometry></collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="2.0" effort="20"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0.125 0 0"/><mass value="0.5"/><inertia ixx="0.0002" iyy="0.0027" izz="0.0027" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.25"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.25"/></geometry></collision>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0.25 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="2.0" effort="10"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="0.125 0 0"/><mass value="0.5"/><inertia ixx="0.0002" iyy="0.0027" izz="0.0027" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.25"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.25"/></geometry></collision>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="0.25 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="2.0" effort="5"/>
  </joint>
  <link name="link3">
    <inertial><origin xyz="0.125 0 0"/><mass value="0.5"/><inertia ixx="0.0002" iyy="0.0027" izz="0.0027" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.25"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.25"/></geometry></collision>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/><origin xyz="0.25 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="2.0" effort="2"/>
  </joint>
  <link name="link4">
    <inertial><origin xyz="0.125 0 0"/><mass value="0.5"/><inertia ixx="0.0002" iyy="0.0027" izz="0.0027" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.25"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.25"/></geometry></collision>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link4"/><child link="tip"/><origin xyz="0.25 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
