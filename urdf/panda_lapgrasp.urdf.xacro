<?xml version="1.0"?>
<!--
  panda_lapgrasp: the Franka Emika Panda of example-robot-data carrying the
  lapgrasp instrument (lapgrasp.urdf.xacro) on its flange in place of the
  Franka hand.

  Both robots are included, not copied: the Panda from the installed
  example-robot-data wheel (lapgrasp registers its share folder, so
  $(find example-robot-data) resolves without ROS or ROS_PACKAGE_PATH), the
  grasper from beside this file. Every xacro argument of the grasper (L1,
  steel_density, ...) is an argument of this file too: xacro arguments are
  global, so lapgrasp's arg option (L1=0.3) sets the rod length here as well.

  The hand is replaced: xacro cannot delete what an included file declares,
  so <lapgrasp:remove_subtree link="panda_hand"/> asks lapgrasp to remove
  panda_hand, every link below it (panda_hand_tcp, both fingers), the joints
  into them (panda_hand_joint, panda_finger_joint1/2, ...) and their
  transmissions from the rendered URDF (lapgrasp.description).

  Kinematic chain:
    panda_link0 -panda_joint1..7-> panda_link7 -fixed-> panda_link8 (flange)
      -flange_to_grasper (fixed)-> base_link -roll-> housing -> ... -> tip
  The grasper's roll joint turns its rod to -z of base_link, so the mount
  flips base_link about x: the rod leaves the flange along +z of panda_link8.
  The mount also turns it by -pi/4 about z, as the Franka hand is turned, so
  at roll = 0 the housing frame is oriented as panda_hand was.
-->
<robot name="panda_lapgrasp"
       xmlns:xacro="http://www.ros.org/wiki/xacro"
       xmlns:lapgrasp="https://lapgrasp.dev/urdf">

  <xacro:include filename="$(find example-robot-data)/robots/panda_description/urdf/panda.urdf"/>
  <xacro:include filename="lapgrasp.urdf.xacro"/>

  <!-- the Franka hand and its fingers go; the grasper takes their place -->
  <lapgrasp:remove_subtree link="panda_hand"/>

  <joint name="flange_to_grasper" type="fixed">
    <parent link="panda_link8"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="${pi} 0 ${-pi/4}"/>
  </joint>
</robot>
