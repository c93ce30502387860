<?xml version="1.0"?>
<!-- A 5-link planar arm with tapering links (0.5/0.4/0.4/0.3/0.2 m, 2/1.5/1/0.6/0.3 kg). -->
<robot name="planar_5link">
  <!-- Fixed base: the root frame is the world; the arm moves in its x-y plane. -->
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="10000" velocity="100"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Uniform rod: 0.5 m, 2 kg, centre of mass at mid-length, I_zz = m l^2 / 12. -->
  <link name="link1">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.041666666666666664" iyz="0" izz="0.041666666666666664"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.5"/></geometry>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="10000" velocity="100"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Uniform rod: 0.4 m, 1.5 kg, centre of mass at mid-length, I_zz = m l^2 / 12. -->
  <link name="link2">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.020000000000000004" iyz="0" izz="0.020000000000000004"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.4"/></geometry>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="10000" velocity="100"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Uniform rod: 0.4 m, 1 kg, centre of mass at mid-length, I_zz = m l^2 / 12. -->
  <link name="link3">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.013333333333333336" iyz="0" izz="0.013333333333333336"/>
    </inertial>
    <visual>
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.4"/></geometry>
    </visual>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="10000" velocity="100"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Uniform rod: 0.3 m, 0.6 kg, centre of mass at mid-length, I_zz = m l^2 / 12. -->
  <link name="link4">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.0045" iyz="0" izz="0.0045"/>
    </inertial>
    <visual>
      <origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.3"/></geometry>
    </visual>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="10000" velocity="100"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Uniform rod: 0.2 m, 0.3 kg, centre of mass at mid-length, I_zz = m l^2 / 12. -->
  <link name="link5">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.2"/></geometry>
    </visual>
  </link>
  <!-- The tip frame at the end of the last link (a massless fixed child). -->
  <joint name="tip_joint" type="fixed">
    <parent link="link5"/>
    <child link="tip"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
