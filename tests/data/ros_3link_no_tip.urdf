<?xml version="1.0"?>
<!-- A ROS-style planar 3-link arm with no tip link: 3 continuous joints about z, 1 m links drawn
     as visual cylinders along x (rpy="1.57 0 1.57", as ROS tutorials write it), the last link
     `wrist_link` ending 1 m beyond its joint. Its collision cylinder is longer (1.2 m) so that a
     test can tell that the visual is used first. Written for the tests. -->
<robot name="ros_3link_no_tip">
  <link name="base_link">
    <visual>
      <geometry><box size="0.2 0.2 0.1"/></geometry>
    </visual>
  </link>

  <joint name="shoulder_joint" type="continuous">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="shoulder_link">
    <visual>
      <origin rpy="1.57 0 1.57" xyz="0.5 0 0"/>
      <geometry><cylinder length="1" radius="0.04"/></geometry>
    </visual>
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0835" iyz="0" izz="0.0835"/>
    </inertial>
  </link>

  <joint name="elbow_joint" type="continuous">
    <parent link="shoulder_link"/>
    <child link="elbow_link"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="elbow_link">
    <visual>
      <origin rpy="1.57 0 1.57" xyz="0.5 0 0"/>
      <geometry><cylinder length="1" radius="0.04"/></geometry>
    </visual>
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0835" iyz="0" izz="0.0835"/>
    </inertial>
  </link>

  <joint name="wrist_joint" type="continuous">
    <parent link="elbow_link"/>
    <child link="wrist_link"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="wrist_link">
    <visual>
      <origin rpy="1.57 0 1.57" xyz="0.5 0 0"/>
      <geometry><cylinder length="1" radius="0.04"/></geometry>
    </visual>
    <collision>
      <origin rpy="1.57 0 1.57" xyz="0.6 0 0"/>
      <geometry><cylinder length="1.2" radius="0.04"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0835" iyz="0" izz="0.0835"/>
    </inertial>
  </link>
</robot>
