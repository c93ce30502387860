<?xml version="1.0"?>
<!-- A ROS-style planar 3-link arm as third-party packages write it: continuous joints with no
     <limit> (so no velocity or effort limit), a base link without <inertial>, an offset first
     joint, unequal link masses and comments inside the inertial blocks. Written for the tests. -->
<robot name="ros_style_3link">
  <link name="base_link">
    <visual>
      <geometry><box size="0.2 0.2 0.2"/></geometry>
      <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
    </visual>
  </link>

  <joint name="shoulder" type="continuous">
    <parent link="base_link"/>
    <child link="upper_arm"/>
    <origin xyz="0.1 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="upper_arm">
    <visual>
      <geometry><cylinder length="1.0" radius="0.05"/></geometry>
      <origin rpy="1.57 0 1.57" xyz="0.5 0 0"/>
    </visual>
    <inertial>
      <mass value="2"/> <!-- kg -->
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.17" iyz="0.0" izz="0.17"/>
      <origin rpy="0 0 0" xyz="0.5 0 0.0"/> <!-- after the inertia, as some authors write it -->
    </inertial>
  </link>

  <joint name="elbow" type="continuous">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="1.0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="forearm">
    <inertial>
      <mass value="1"/>
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.085" iyz="0.0" izz="0.085"/>
      <origin rpy="0 0 0" xyz="0.5 0 0.0"/>
    </inertial>
  </link>

  <joint name="wrist" type="continuous">
    <parent link="forearm"/>
    <child link="hand"/>
    <origin xyz="1.0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="hand">
    <inertial>
      <mass value="1"/>
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.085" iyz="0.0" izz="0.085"/>
      <origin rpy="0 0 0" xyz="0.5 0 0.0"/>
    </inertial>
  </link>
</robot>
