<?xml version="1.0"?>
<!-- ABB IRB 2400/16 (IRC5). Kinematics from the ABB product specification (axis 2 at 100 / 615 mm, lower arm 705, upper arm 135 / 755, wrist-flange 85 mm); joint zero and directions as on the ABB FlexPendant; root base_link = ABB base frame; tool0 = RAPID tool0 (z out of the flange). Simple cylinder/box shapes written for helmetcam. -->
<robot name="abb_irb2400">
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.10000000000000001" rpy="0 0 0"/>
      <geometry><box size="0.5 0.5 0.20000000000000001"/></geometry>
      <material name="abb_grey"><color rgba="0.29999999999999999 0.29999999999999999 0.29999999999999999 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.10000000000000001" rpy="0 0 0"/>
      <geometry><box size="0.5 0.5 0.20000000000000001"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_1">
    <visual>
      <origin xyz="0 0 0.34999999999999998" rpy="0 0 0"/>
      <geometry><cylinder radius="0.17" length="0.3"/></geometry>
      <material name="abb_orange"><color rgba="0.94999999999999996 0.55000000000000004 0.10000000000000001 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.34999999999999998" rpy="0 0 0"/>
      <geometry><cylinder radius="0.17" length="0.3"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.10000000000000001 0 0.61499999999999999" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.13" length="0.3"/></geometry>
      <material name="abb_orange"><color rgba="0.94999999999999996 0.55000000000000004 0.10000000000000001 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.10000000000000001 0 0.61499999999999999" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.13" length="0.3"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_2">
    <visual>
      <origin xyz="0 0 0.34999999999999998" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.58"/></geometry>
      <material name="abb_orange"><color rgba="0.94999999999999996 0.55000000000000004 0.10000000000000001 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.34999999999999998" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.58"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_3">
    <visual>
      <origin xyz="0.02 0 0.13500000000000001" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.1" length="0.3"/></geometry>
      <material name="abb_orange"><color rgba="0.94999999999999996 0.55000000000000004 0.10000000000000001 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.02 0 0.13500000000000001" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.1" length="0.3"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_4">
    <visual>
      <origin xyz="0.27000000000000002 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.4"/></geometry>
      <material name="abb_orange"><color rgba="0.94999999999999996 0.55000000000000004 0.10000000000000001 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.27000000000000002 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.4"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_5">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="abb_orange"><color rgba="0.94999999999999996 0.55000000000000004 0.10000000000000001 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_6">
    <visual>
      <origin xyz="0.059999999999999998 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.05"/></geometry>
      <material name="abb_grey"><color rgba="0.29999999999999999 0.29999999999999999 0.29999999999999999 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.059999999999999998 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.05"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="tool0">
  </link>
  <link name="base">
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1415926535897931" upper="3.1415926535897931" velocity="2.617993878" effort="0"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.10000000000000001 0 0.61499999999999999" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.7453292519943295" upper="1.9198621771937625" velocity="2.617993878" effort="0"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.70499999999999996" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0471975511965976" upper="1.1344640137963142" velocity="2.617993878" effort="0"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0.25800000000000001 0 0.13500000000000001" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.4906585039886591" upper="3.4906585039886591" velocity="6.283185307" effort="0"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0.497 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="6.283185307" effort="0"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0.085000000000000006 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.9813170079773181" upper="6.9813170079773181" velocity="7.853981634" effort="0"/>
  </joint>
  <joint name="joint_6-tool0" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <joint name="base_link-base" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
