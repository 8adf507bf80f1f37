<?xml version="1.0"?>
<!--
  Two-link arm with discrete variable stiffness actuators (DVSA), nominal CAD model.
  The arm moves in the vertical x-y plane (both joints rotate about z; gravity is -y,
  set by vsadyn.sim.nominal_arm from config arm.gravity, because URDF carries no gravity). The table top is the plane
  y = 0 through the base joint. Joint 1 at q1 = 0 points link 1 along +x; q2 is the
  elbow angle relative to link 1.
  ASSUMPTIONS: the published DVSA arm's geometry and inertias are not available;
  these numbers are stated assumptions of this library (see vsadyn/sim/config.py).
-->
<robot name="dvsa_2link">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="40" velocity="6"/>
  </joint>
  <link name="link1">
    <inertial>
      <!-- 0.30 m aluminium link carrying the joint-2 DVSA near its tip -->
      <origin xyz="0.16 0 0" rpy="0 0 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.0006" ixy="0" ixz="0" iyy="0.0150" iyz="0" izz="0.0150"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.30 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="25" velocity="6"/>
  </joint>
  <link name="link2">
    <inertial>
      <!-- 0.25 m link with a small end plate -->
      <origin xyz="0.12 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0060" iyz="0" izz="0.0060"/>
    </inertial>
  </link>
  <joint name="ee_fixed" type="fixed">
    <parent link="link2"/>
    <child link="ee"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/>
  </joint>
  <link name="ee"/>
</robot>
