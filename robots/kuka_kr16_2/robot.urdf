<?xml version="1.0"?>
<!-- KUKA KR 16-2 (KR C4). Kinematics from the KUKA data sheet dimensions (A1 height 675, A1-A2 260, A2-A3 680, A3-wrist 670 / -35, wrist-flange 158 mm); joint axes, zero and directions as on the KUKA pendant; root base_link = $ROBROOT; tool0 = $FLANGE (z out of the flange). Collision and visual shapes are simple cylinders/boxes written for helmetcam. -->
<robot name="kuka_kr16_2">
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><box size="0.5 0.5 0.22"/></geometry>
      <material name="kuka_black"><color rgba="0.14999999999999999 0.14999999999999999 0.14999999999999999 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><box size="0.5 0.5 0.22"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_1">
    <visual>
      <origin xyz="0 0 -0.29999999999999999" rpy="0 0 0"/>
      <geometry><cylinder radius="0.2" length="0.16"/></geometry>
      <material name="kuka_orange"><color rgba="0.95999999999999996 0.46999999999999997 0 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.29999999999999999" rpy="0 0 0"/>
      <geometry><cylinder radius="0.2" length="0.16"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.12 0 -0.10000000000000001" rpy="0 0 0"/>
      <geometry><cylinder radius="0.16" length="0.3"/></geometry>
      <material name="kuka_orange"><color rgba="0.95999999999999996 0.46999999999999997 0 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.12 0 -0.10000000000000001" rpy="0 0 0"/>
      <geometry><cylinder radius="0.16" length="0.3"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_2">
    <visual>
      <origin xyz="0.34000000000000002 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.09" length="0.62"/></geometry>
      <material name="kuka_orange"><color rgba="0.95999999999999996 0.46999999999999997 0 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.34000000000000002 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.09" length="0.62"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.14" length="0.3"/></geometry>
      <material name="kuka_orange"><color rgba="0.95999999999999996 0.46999999999999997 0 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.14" length="0.3"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_3">
    <visual>
      <origin xyz="0.050000000000000003 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.12" length="0.36"/></geometry>
      <material name="kuka_orange"><color rgba="0.95999999999999996 0.46999999999999997 0 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.050000000000000003 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.12" length="0.36"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.29999999999999999 0 -0.035000000000000003" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.075" length="0.24"/></geometry>
      <material name="kuka_orange"><color rgba="0.95999999999999996 0.46999999999999997 0 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.29999999999999999 0 -0.035000000000000003" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.075" length="0.24"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_4">
    <visual>
      <origin xyz="-0.17999999999999999 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.24"/></geometry>
      <material name="kuka_orange"><color rgba="0.95999999999999996 0.46999999999999997 0 1"/></material>
    </visual>
    <collision>
      <origin xyz="-0.17999999999999999 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.07" length="0.24"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_5">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.065" length="0.13"/></geometry>
      <material name="kuka_orange"><color rgba="0.95999999999999996 0.46999999999999997 0 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.065" length="0.13"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link_6">
    <visual>
      <origin xyz="0.13 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.056"/></geometry>
      <material name="kuka_black"><color rgba="0.14999999999999999 0.14999999999999999 0.14999999999999999 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.13 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.056"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="tool0">
  </link>
  <link name="base">
  </link>
  <joint name="joint_a1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.67500000000000004" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.2288591161895095" upper="3.2288591161895095" velocity="2.722713633" effort="0"/>
  </joint>
  <joint name="joint_a2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.26000000000000001 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.7052603405912108" upper="0.6108652381980153" velocity="2.722713633" effort="0"/>
  </joint>
  <joint name="joint_a3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0.68000000000000005 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.2689280275926285" upper="2.6878070480712677" velocity="2.722713633" effort="0"/>
  </joint>
  <joint name="joint_a4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0.67000000000000004 0 -0.035000000000000003" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" velocity="5.759586532" effort="0"/>
  </joint>
  <joint name="joint_a5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.2689280275926285" upper="2.2689280275926285" velocity="5.759586532" effort="0"/>
  </joint>
  <joint name="joint_a6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" velocity="10.7337749" effort="0"/>
  </joint>
  <joint name="joint_a6-tool0" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0.158 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <joint name="base_link-base" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
