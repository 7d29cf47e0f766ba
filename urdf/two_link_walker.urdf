<?xml version="1.0"?>
<!--
  Planar two-link (compass) walker of paper section 5.2, moving in the world x-z plane (gravity along -z).

  Kinematic tree, rooted at the hip (the legs hang from it):
    world -(prismatic x: hip_x)-> hip_x_slider -(prismatic z: hip_z)-> hip
          -(revolute +y: stance_hip, theta1)-> stance_leg -(revolute -y: swing_hip, theta2)-> swing_leg
  so q = [p_x, p_z, theta1, theta2].

  Angle conventions (see rh_ddp.robots.two_link_walker):
    theta1 = 0: the stance leg points straight down from the hip; theta1 > 0 rotates it about +y, which moves
                its foot backwards (-x): the hip is ahead of the stance foot.
    theta2    : the swing leg relative to the stance leg, about -y, so the swing leg's absolute angle is
                theta1 - theta2; theta2 > 0 opens the swing foot forwards of the stance foot.
    Both feet at the same height (double support, feet apart): 2*theta1 - theta2 = 0.

  Parameters: legs 1 m long, 5 kg, centre of mass at mid-leg, slender-rod inertia m l^2/12 = 0.41667 kg m^2 about
  the axes across the leg (m r^2/2 = 0.001 kg m^2 about its own axis, radius 0.02 m); hip 10 kg, a solid sphere
  of radius 0.1 m (2/5 m r^2 = 0.04 kg m^2; the hip only translates, so this inertia never enters the dynamics).
  The prismatic slider link is massless: the whole robot moves with it.
-->
<robot name="two_link_walker">
  <material name="hip_grey"><color rgba="0.35 0.35 0.40 1.0"/></material>
  <material name="stance_blue"><color rgba="0.20 0.40 0.80 1.0"/></material>
  <material name="swing_orange"><color rgba="0.90 0.50 0.15 1.0"/></material>
  <material name="foot_black"><color rgba="0.10 0.10 0.10 1.0"/></material>

  <link name="world"/>

  <link name="hip_x_slider"/>

  <joint name="hip_x" type="prismatic">
    <parent link="world"/>
    <child link="hip_x_slider"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-100.0" upper="100.0" effort="0.0" velocity="100.0"/>
  </joint>

  <link name="hip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.04" ixy="0.0" ixz="0.0" iyy="0.04" iyz="0.0" izz="0.04"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.1"/></geometry>
      <material name="hip_grey"/>
    </visual>
  </link>

  <joint name="hip_z" type="prismatic">
    <parent link="hip_x_slider"/>
    <child link="hip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-100.0" upper="100.0" effort="0.0" velocity="100.0"/>
  </joint>

  <link name="stance_leg">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.4166666666666667" ixy="0.0" ixz="0.0" iyy="0.4166666666666667" iyz="0.0" izz="0.001"/>
    </inertial>
    <visual>
      <!-- URDF cylinders are centred on their origin and aligned with the local z axis -->
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="1.0"/></geometry>
      <material name="stance_blue"/>
    </visual>
  </link>

  <joint name="stance_hip" type="revolute">
    <parent link="hip"/>
    <child link="stance_leg"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- revolute (not continuous) keeps nq = 1 for this joint in Pinocchio -->
    <limit lower="-3.14159" upper="3.14159" effort="100.0" velocity="50.0"/>
  </joint>

  <link name="swing_leg">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.4166666666666667" ixy="0.0" ixz="0.0" iyy="0.4166666666666667" iyz="0.0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="1.0"/></geometry>
      <material name="swing_orange"/>
    </visual>
  </link>

  <joint name="swing_hip" type="revolute">
    <parent link="stance_leg"/>
    <child link="swing_leg"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="100.0" velocity="50.0"/>
  </joint>

  <!-- point feet at the leg tips; fixed joints become operational frames in Pinocchio -->
  <link name="stance_foot">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
      <material name="foot_black"/>
    </visual>
  </link>

  <joint name="stance_foot_joint" type="fixed">
    <parent link="stance_leg"/>
    <child link="stance_foot"/>
    <origin xyz="0 0 -1.0" rpy="0 0 0"/>
  </joint>

  <link name="swing_foot">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
      <material name="foot_black"/>
    </visual>
  </link>

  <joint name="swing_foot_joint" type="fixed">
    <parent link="swing_leg"/>
    <child link="swing_foot"/>
    <origin xyz="0 0 -1.0" rpy="0 0 0"/>
  </joint>
</robot>
