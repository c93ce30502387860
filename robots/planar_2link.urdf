<?xml version="1.0"?>
<!-- A 2-link planar arm with unequal links (0.8 m / 1.5 kg, 0.6 m / 0.7 kg). -->
<robot name="planar_2link">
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
  <!-- Uniform rod: 0.8 m, 1.5 kg, centre of mass at mid-length, I_zz = m l^2 / 12. -->
  <link name="link1">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.08000000000000002" iyz="0" izz="0.08000000000000002"/>
    </inertial>
    <visual>
      <origin xyz="0.4 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.8"/></geometry>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.8 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="10000" velocity="100"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Uniform rod: 0.6 m, 0.7 kg, centre of mass at mid-length, I_zz = m l^2 / 12. -->
  <link name="link2">
    <inertial>
      <origin xyz="0.3 0 0" rpy="0 0 0"/>
      <mass value="0.7"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.021" iyz="0" izz="0.021"/>
    </inertial>
    <visual>
      <origin xyz="0.3 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.6"/></geometry>
    </visual>
  </link>
  <!-- The tip frame at the end of the last link (a massless fixed child). -->
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0.6 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
