<?xml version="1.0"?>
<!-- The two-link arm of the reference paper (nominal model): point masses m1 = 0.4 kg and
     m2 = 0.6 kg at the ends of massless links l1 = 1.0 m and l2 = 1.4 m.
     Angles are measured from the horizontal (+x); gravity (-z) lies in the plane of
     motion (x-z). Both joints turn about -y, so a positive angle lifts the link.
     The visual geometry (cylinders for links, spheres for masses) carries no inertia. -->
<robot name="two_link_nominal">
  <material name="link"><color rgba="0.55 0.6 0.68 1"/></material>
  <material name="mass"><color rgba="0.85 0.35 0.2 1"/></material>
  <link name="base_link">
    <visual>
      <geometry><box size="0.12 0.12 0.12"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="1000" velocity="30"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.025" length="1.0"/></geometry>
      <material name="link"/>
    </visual>
    <visual>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.052"/></geometry>
      <material name="mass"/>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="1000" velocity="30"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="1.4 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.7 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.025" length="1.4"/></geometry>
      <material name="link"/>
    </visual>
    <visual>
      <origin xyz="1.4 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="mass"/>
    </visual>
  </link>
  <!-- the tip, where the mass m2 sits: the default frame for a payload -->
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="1.4 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
