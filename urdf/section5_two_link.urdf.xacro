<?xml version="1.0"?>
<!--
  The plant of the paper's Section 5: a planar two-link arm at unit scale
  (Spong, Hutchinson and Vidyasagar, Robot Modeling and Control, the paper's
  ref. 16, sec. 7.4), moving in a vertical plane under gravity.

  Why this plant: the paper gives no plant parameters, but its numbers
  (d = [1, 0.5] N m, gains of order 1, errors of a fraction of a radian)
  belong to a joint-space inertia of order 1 kg m^2. On the real 8 mm
  grasper (wrist inertia ~1e-7 kg m^2 plus servo armature) the same torque
  is several times the actuators' limits and drives transients of many
  radians. So Section 5 is reproduced here, and realistic tremor torques are
  run on urdf/lapgrasp.urdf.xacro.

  Each link is a uniform solid cylinder of mass m, length l and radius r
  along its x axis; the joints turn about z. The base turns the arm's plane
  upright: q = 0 is horizontal, gravity pulls along -y of the base frame.
  The mass matrix (Spong eq. 7.87, with I = m (3 r^2 + l^2) / 12) is
    M11 = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos q2) + I1 + I2
    M12 = m2 (lc2^2 + l1 lc2 cos q2) + I2,   M22 = m2 lc2^2 + I2.
-->
<robot name="section5_two_link" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="m1" default="1.0"/>     <!-- [kg] -->
  <xacro:arg name="m2" default="1.0"/>     <!-- [kg] -->
  <xacro:arg name="l1" default="1.0"/>     <!-- [m] -->
  <xacro:arg name="l2" default="1.0"/>     <!-- [m] -->
  <xacro:arg name="radius" default="0.02"/>  <!-- [m], both links -->
  <xacro:arg name="effort" default="100.0"/>     <!-- [N m]: the paper states no limit; far above Fig. 9's inputs -->
  <xacro:arg name="velocity" default="10.0"/>    <!-- [rad/s] -->
  <xacro:arg name="limit" default="${pi}"/>      <!-- [rad], +- -->

  <xacro:property name="r" value="$(arg radius)"/>

  <material name="link_blue"><color rgba="0.20 0.40 0.80 1"/></material>
  <material name="link_orange"><color rgba="0.90 0.50 0.10 1"/></material>
  <material name="joint_grey"><color rgba="0.30 0.30 0.30 1"/></material>

  <xacro:macro name="rod" params="name m l material">
    <link name="${name}">
      <inertial>
        <origin xyz="${l/2} 0 0" rpy="0 0 0"/>
        <mass value="${m}"/>
        <inertia ixx="${m*r**2/2}" ixy="0" ixz="0"
                 iyy="${m*(3*r**2 + l**2)/12}" iyz="0"
                 izz="${m*(3*r**2 + l**2)/12}"/>
      </inertial>
      <visual>
        <origin xyz="${l/2} 0 0" rpy="0 ${pi/2} 0"/>
        <geometry><cylinder radius="${r}" length="${l}"/></geometry>
        <material name="${material}"/>
      </visual>
      <visual>
        <geometry><sphere radius="${2*r}"/></geometry>
        <material name="joint_grey"/>
      </visual>
      <collision>
        <origin xyz="${l/2} 0 0" rpy="0 ${pi/2} 0"/>
        <geometry><cylinder radius="${r}" length="${l}"/></geometry>
      </collision>
    </link>
  </xacro:macro>

  <link name="base_link"/>
  <xacro:rod name="link1" m="$(arg m1)" l="$(arg l1)" material="link_blue"/>
  <xacro:rod name="link2" m="$(arg m2)" l="$(arg l2)" material="link_orange"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <!-- the arm's plane stands upright: base z -> world -y, base y -> world z -->
    <origin xyz="0 0 0" rpy="${pi/2} 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="${-$(arg limit)}" upper="$(arg limit)" effort="$(arg effort)" velocity="$(arg velocity)"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="$(arg l1) 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="${-$(arg limit)}" upper="$(arg limit)" effort="$(arg effort)" velocity="$(arg velocity)"/>
  </joint>
  <joint name="link2_to_tip" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="$(arg l2) 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
