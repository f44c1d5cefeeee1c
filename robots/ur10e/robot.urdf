<?xml version="1.0"?>
<!-- Universal Robots UR10e (e-Series). Kinematics from the published UR10e DH parameters (d1 180.7, a2 -612.7, a3 -571.55, d4 174.15, d5 119.85, d6 116.55 mm); the root link 'base' is the controller's base frame (URScript p[...] poses; ROS base_link is rotated 180 deg about z, kept as a child link); tool0 = the tool flange (z out). Joint zero/directions as on the teach pendant. Simple cylinder shapes written for helmetcam. -->
<robot name="ur10e">
  <link name="base">
    <visual>
      <origin xyz="0 0 0.050000000000000003" rpy="0 0 0"/>
      <geometry><cylinder radius="0.095" length="0.1"/></geometry>
      <material name="ur_grey"><color rgba="0.75 0.78000000000000003 0.80000000000000004 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.050000000000000003" rpy="0 0 0"/>
      <geometry><cylinder radius="0.095" length="0.1"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="shoulder_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.18"/></geometry>
      <material name="ur_blue"><color rgba="0.25 0.55000000000000004 0.84999999999999998 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.18"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="upper_arm_link">
    <visual>
      <origin xyz="-0.30635000000000001 0 0.17599999999999999" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.075" length="0.5"/></geometry>
      <material name="ur_grey"><color rgba="0.75 0.78000000000000003 0.80000000000000004 1"/></material>
    </visual>
    <collision>
      <origin xyz="-0.30635000000000001 0 0.17599999999999999" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.075" length="0.5"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.14"/></geometry>
      <material name="ur_grey"><color rgba="0.75 0.78000000000000003 0.80000000000000004 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.14"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="forearm_link">
    <visual>
      <origin xyz="-0.285775 0 0.040000000000000001" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.46"/></geometry>
      <material name="ur_grey"><color rgba="0.75 0.78000000000000003 0.80000000000000004 1"/></material>
    </visual>
    <collision>
      <origin xyz="-0.285775 0 0.040000000000000001" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.46"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.089999999999999997" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.12"/></geometry>
      <material name="ur_grey"><color rgba="0.75 0.78000000000000003 0.80000000000000004 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.089999999999999997" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.12"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="wrist_1_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="ur_blue"><color rgba="0.25 0.55000000000000004 0.84999999999999998 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="wrist_2_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="ur_blue"><color rgba="0.25 0.55000000000000004 0.84999999999999998 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="wrist_3_link">
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.04"/></geometry>
      <material name="ur_grey"><color rgba="0.75 0.78000000000000003 0.80000000000000004 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.04"/></geometry>
    </collision>
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="tool0">
  </link>
  <link name="base_link">
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1807" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="2.094395102" effort="0"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="2.094395102" effort="0"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.61270000000000002 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1415926535897931" upper="3.1415926535897931" velocity="3.141592654" effort="0"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.57155 0 0.17415" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="3.141592654" effort="0"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.11985 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="3.141592654" effort="0"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.11655 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" velocity="3.141592654" effort="0"/>
  </joint>
  <joint name="wrist_3-tool0" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="base-base_link" type="fixed">
    <parent link="base"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 3.1415926535897931"/>
  </joint>
</robot>
