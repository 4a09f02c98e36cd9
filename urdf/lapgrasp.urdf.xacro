<?xml version="1.0"?>
<!--
  lapgrasp: the robotic laparoscopic grasper of Aminzadeh Ghavifekr et al.
  (sections 2-3), as an 8 mm class instrument.

  Kinematic chain (the paper's Fig. 5):
    base_link -roll-> housing (+ shaft, + coating, + spring, fixed)
              -wrist_pitch (about z1)-> pitch_link
              -wrist_yaw (about z2)-> yaw_link
              -spring_elongation (along z3, near-zero range)-> gripper
              -jaw-> jaw_1, -jaw_mimic (= -jaw)-> jaw_2;  gripper -fixed-> tip

  The housing with its servo motors and the connecting rod rotate together
  about the rod axis (roll). The spring of length L2 is replaced, as in the
  paper, by two revolute joints and one prismatic joint placed L2 from the
  start of the spring. The rod points along +z of the roll frame; the mount
  turns it to point down (-z of the world), as an instrument entering a port.

  Every number below is a xacro argument (SI units). Defaults are an 8 mm
  class instrument; sources are those collected in the project's domain notes:
    [dvrk]   jhu-dvrk/dvrk_model (PSM_instrument, PSM_0091m_wrist, PSM_006_tip)
    [saw]    jhu-dvrk/sawIntuitiveResearchKit core/share/tool/*.json (ProGrasp 420093)
    [fls]    BerkeleyAutomation/FLSpegtransferHO dvrkVariables.py
    [abme]   Ann Biomed Eng 2018, doi 10.1007/s10439-018-2036-4
    [ss316]  makeitfrom, AISI 316: 8000 kg/m^3
    [peek]   finemech ft005: PEEK 1320 kg/m^3, PTFE 2170 kg/m^3
    [robotis] ROBOTIS e-manual, XL-320
  No public source gives measured masses or inertias of instrument links:
  every mass and inertia here is COMPUTED from geometry and density by the
  macros below, and is an estimate.
-->
<robot name="lapgrasp" xmlns:xacro="http://www.ros.org/wiki/xacro">

  <!-- Geometry [m] -->
  <xacro:arg name="housing_radius" default="0.030"/>    <!-- estimate, 8 mm class tool housing -->
  <xacro:arg name="housing_length" default="0.100"/>    <!-- estimate -->
  <xacro:arg name="L1" default="0.35"/>                 <!-- connecting rod; dVRK Classic shaft 0.4162 [dvrk] -->
  <xacro:arg name="shaft_outer_diameter" default="0.008"/>  <!-- 8 mm class [abme] -->
  <xacro:arg name="shaft_inner_diameter" default="0.006"/>  <!-- SS316 tube wall 1 mm, estimate -->
  <xacro:arg name="coating_thickness" default="0.0002"/>    <!-- plastic coat, estimate -->
  <xacro:arg name="L2" default="0.010"/>                <!-- spring length, estimate of the order of the wrist -->
  <xacro:arg name="spring_fill" default="0.5"/>         <!-- coil's solid fraction of its tube envelope, estimate -->
  <xacro:arg name="pitch_yaw_spacing" default="0.0091"/>  <!-- pitch-to-yaw axes, 8 mm tools [dvrk] -->
  <xacro:arg name="clevis_thickness" default="0.001"/>  <!-- gripper base disc, estimate -->
  <xacro:arg name="jaw_length" default="0.0102"/>       <!-- tip past the yaw axis [dvrk PSM_006_tip] -->
  <xacro:arg name="jaw_width" default="0.0022"/>        <!-- estimate: 0.36 g per jaw -->
  <xacro:arg name="jaw_thickness" default="0.002"/>     <!-- estimate -->

  <!-- Densities [kg/m^3] -->
  <xacro:arg name="housing_density" default="990"/>     <!-- effective: 0.28 kg over the housing cylinder, estimate -->
  <xacro:arg name="steel_density" default="8000"/>      <!-- SS316 [ss316] -->
  <xacro:arg name="coating_density" default="1320"/>    <!-- PEEK [peek] -->

  <!-- Limits: ProGrasp 420093 [saw]; velocity [fls] -->
  <xacro:arg name="roll_limit" default="${260*pi/180}"/>     <!-- [rad] -->
  <xacro:arg name="roll_effort" default="0.33"/>             <!-- [N m] -->
  <xacro:arg name="pitch_limit" default="${80*pi/180}"/>
  <xacro:arg name="pitch_effort" default="0.25"/>
  <xacro:arg name="yaw_limit" default="${80*pi/180}"/>
  <xacro:arg name="yaw_effort" default="0.20"/>
  <!-- jaw: the dVRK jaw opening is -20..80 deg with jaw_1/jaw_2 at +-0.5 x jaw;
       here `jaw` is the angle of jaw_1, so its range is half of that. -->
  <xacro:arg name="jaw_lower" default="${-10*pi/180}"/>
  <xacro:arg name="jaw_upper" default="${40*pi/180}"/>
  <xacro:arg name="jaw_effort" default="0.16"/>
  <xacro:arg name="joint_velocity" default="8.0"/>           <!-- [rad/s] -->
  <!-- the spring length is constant: a near-zero range, and the axial force a
       cable-loaded spring is built for (estimate) -->
  <xacro:arg name="spring_range" default="0.00005"/>        <!-- [m], +- -->
  <xacro:arg name="spring_effort" default="5.0"/>           <!-- [N], estimate -->
  <xacro:arg name="spring_velocity" default="0.01"/>        <!-- [m/s], estimate -->

  <!-- Joint losses (Pinocchio parses these; lapgrasp's simulator applies them) -->
  <xacro:arg name="joint_damping" default="1e-4"/>   <!-- [N m s/rad], estimate -->
  <xacro:arg name="joint_friction" default="0.0"/>   <!-- [N m], Coulomb, estimate -->

  <!-- Actuators: a small geared servo per joint. Reflected rotor inertia
       (armature) = rotor_inertia * gear_ratio^2 is added to M(q) by lapgrasp's
       loader (Pinocchio's model.armature). -->
  <xacro:arg name="servo_gear_ratio" default="238"/>        <!-- XL-320 [robotis] -->
  <xacro:arg name="servo_rotor_inertia" default="5e-10"/>   <!-- [kg m^2], coreless micro motor, estimate -->

  <xacro:property name="rh" value="$(arg housing_radius)"/>
  <xacro:property name="lh" value="$(arg housing_length)"/>
  <xacro:property name="L1" value="$(arg L1)"/>
  <xacro:property name="L2" value="$(arg L2)"/>
  <xacro:property name="ro" value="${$(arg shaft_outer_diameter)/2}"/>
  <xacro:property name="ri" value="${$(arg shaft_inner_diameter)/2}"/>
  <xacro:property name="rc" value="${ro + $(arg coating_thickness)}"/>
  <xacro:property name="rho_s" value="$(arg steel_density)"/>
  <xacro:property name="spacing" value="$(arg pitch_yaw_spacing)"/>
  <xacro:property name="tc" value="$(arg clevis_thickness)"/>
  <xacro:property name="lj" value="$(arg jaw_length)"/>
  <xacro:property name="wj" value="$(arg jaw_width)"/>
  <xacro:property name="hj" value="$(arg jaw_thickness)"/>

  <!-- Inertials computed from shape and density ============================ -->

  <!-- Hollow cylinder along z, radii r_in < r_out, from z0 to z0 + length. -->
  <xacro:macro name="tube_inertial" params="density r_out r_in length z0">
    <xacro:property name="m" value="${density*pi*(r_out**2 - r_in**2)*length}"/>
    <inertial>
      <origin xyz="0 0 ${z0 + length/2}" rpy="0 0 0"/>
      <mass value="${m}"/>
      <inertia ixx="${m*(3*(r_out**2 + r_in**2) + length**2)/12}" ixy="0" ixz="0"
               iyy="${m*(3*(r_out**2 + r_in**2) + length**2)/12}" iyz="0"
               izz="${m*(r_out**2 + r_in**2)/2}"/>
    </inertial>
  </xacro:macro>

  <!-- Box with sides (sx, sy, sz), centred at (xc, 0, zc). -->
  <xacro:macro name="box_inertial" params="density sx sy sz xc zc">
    <xacro:property name="m" value="${density*sx*sy*sz}"/>
    <inertial>
      <origin xyz="${xc} 0 ${zc}" rpy="0 0 0"/>
      <mass value="${m}"/>
      <inertia ixx="${m*(sy**2 + sz**2)/12}" ixy="0" ixz="0"
               iyy="${m*(sx**2 + sz**2)/12}" iyz="0"
               izz="${m*(sx**2 + sy**2)/12}"/>
    </inertial>
  </xacro:macro>

  <xacro:macro name="tube_visual" params="r length z0 material">
    <visual>
      <origin xyz="0 0 ${z0 + length/2}" rpy="0 0 0"/>
      <geometry><cylinder radius="${r}" length="${length}"/></geometry>
      <material name="${material}"/>
    </visual>
  </xacro:macro>

  <xacro:macro name="tube_collision" params="r length z0">
    <collision>
      <origin xyz="0 0 ${z0 + length/2}" rpy="0 0 0"/>
      <geometry><cylinder radius="${r}" length="${length}"/></geometry>
    </collision>
  </xacro:macro>

  <xacro:macro name="losses">
    <dynamics damping="$(arg joint_damping)" friction="$(arg joint_friction)"/>
  </xacro:macro>

  <xacro:macro name="servo" params="joint">
    <transmission name="${joint}_transmission">
      <type>transmission_interface/SimpleTransmission</type>
      <joint name="${joint}">
        <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      </joint>
      <actuator name="${joint}_servo">
        <mechanicalReduction>$(arg servo_gear_ratio)</mechanicalReduction>
        <rotorInertia>$(arg servo_rotor_inertia)</rotorInertia>
      </actuator>
    </transmission>
  </xacro:macro>

  <material name="housing_grey"><color rgba="0.55 0.57 0.60 1"/></material>
  <material name="coating_blue"><color rgba="0.10 0.20 0.45 1"/></material>
  <material name="spring_steel"><color rgba="0.80 0.80 0.78 1"/></material>
  <material name="steel"><color rgba="0.72 0.74 0.77 1"/></material>
  <material name="jaw_gold"><color rgba="0.85 0.65 0.20 1"/></material>
  <material name="tip_red"><color rgba="0.90 0.10 0.10 1"/></material>

  <!-- Links and joints ====================================================== -->

  <link name="base_link"/>

  <joint name="roll" type="revolute">
    <parent link="base_link"/>
    <child link="housing"/>
    <!-- the instrument points down into the port -->
    <origin xyz="0 0 0" rpy="${pi} 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="${-$(arg roll_limit)}" upper="$(arg roll_limit)"
           effort="$(arg roll_effort)" velocity="$(arg joint_velocity)"/>
    <xacro:losses/>
  </joint>

  <!-- The cylindrical box holding the three servo motors. -->
  <link name="housing">
    <xacro:tube_inertial density="$(arg housing_density)" r_out="${rh}" r_in="0" length="${lh}" z0="0"/>
    <xacro:tube_visual r="${rh}" length="${lh}" z0="0" material="housing_grey"/>
    <xacro:tube_collision r="${rh}" length="${lh}" z0="0"/>
  </link>

  <joint name="housing_to_shaft" type="fixed">
    <parent link="housing"/>
    <child link="shaft"/>
    <origin xyz="0 0 ${lh}" rpy="0 0 0"/>
  </joint>

  <!-- Connecting rod, length L1: stainless steel 316 tube ... -->
  <link name="shaft">
    <xacro:tube_inertial density="${rho_s}" r_out="${ro}" r_in="${ri}" length="${L1}" z0="0"/>
    <xacro:tube_collision r="${rc}" length="${L1}" z0="0"/>
  </link>

  <joint name="shaft_to_coating" type="fixed">
    <parent link="shaft"/>
    <child link="shaft_coating"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <!-- ... with a plastic coating. -->
  <link name="shaft_coating">
    <xacro:tube_inertial density="$(arg coating_density)" r_out="${rc}" r_in="${ro}" length="${L1}" z0="0"/>
    <xacro:tube_visual r="${rc}" length="${L1}" z0="0" material="coating_blue"/>
  </link>

  <joint name="shaft_to_spring" type="fixed">
    <parent link="shaft"/>
    <child link="spring"/>
    <origin xyz="0 0 ${L1}" rpy="0 0 0"/>
  </joint>

  <!-- The spring of length L2: its coil as a partly filled steel tube. -->
  <link name="spring">
    <xacro:tube_inertial density="${rho_s*$(arg spring_fill)}" r_out="${ro}" r_in="${ri}" length="${L2}" z0="0"/>
    <xacro:tube_visual r="${ro*0.95}" length="${L2}" z0="0" material="spring_steel"/>
    <visual>  <!-- coil rings, for the eye only -->
      <origin xyz="0 0 ${L2/4}" rpy="0 0 0"/>
      <geometry><cylinder radius="${ro*1.05}" length="${L2/10}"/></geometry>
      <material name="steel"/>
    </visual>
    <visual>
      <origin xyz="0 0 ${L2/2}" rpy="0 0 0"/>
      <geometry><cylinder radius="${ro*1.05}" length="${L2/10}"/></geometry>
      <material name="steel"/>
    </visual>
    <visual>
      <origin xyz="0 0 ${3*L2/4}" rpy="0 0 0"/>
      <geometry><cylinder radius="${ro*1.05}" length="${L2/10}"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <!-- z1: the first bending joint, L2 from the start of the spring. -->
  <joint name="wrist_pitch" type="revolute">
    <parent link="spring"/>
    <child link="pitch_link"/>
    <origin xyz="0 0 ${L2}" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="${-$(arg pitch_limit)}" upper="$(arg pitch_limit)"
           effort="$(arg pitch_effort)" velocity="$(arg joint_velocity)"/>
    <xacro:losses/>
  </joint>

  <link name="pitch_link">
    <xacro:tube_inertial density="${rho_s}" r_out="${ro}" r_in="${ri}" length="${spacing}" z0="0"/>
    <xacro:tube_visual r="${ro}" length="${spacing}" z0="0" material="steel"/>
    <xacro:tube_collision r="${ro}" length="${spacing}" z0="0"/>
  </link>

  <!-- z2: the second bending joint. -->
  <joint name="wrist_yaw" type="revolute">
    <parent link="pitch_link"/>
    <child link="yaw_link"/>
    <origin xyz="0 0 ${spacing}" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="${-$(arg yaw_limit)}" upper="$(arg yaw_limit)"
           effort="$(arg yaw_effort)" velocity="$(arg joint_velocity)"/>
    <xacro:losses/>
  </joint>

  <!-- A frame of the paper's model only (zero length): no body. -->
  <link name="yaw_link"/>

  <!-- z3: the spring's elongation; the spring length is constant, so its
       range is near zero and it is locked in every reduced model. -->
  <joint name="spring_elongation" type="prismatic">
    <parent link="yaw_link"/>
    <child link="gripper"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="${-$(arg spring_range)}" upper="$(arg spring_range)"
           effort="$(arg spring_effort)" velocity="$(arg spring_velocity)"/>
  </joint>

  <!-- The clevis that carries the jaw pivot. -->
  <link name="gripper">
    <xacro:tube_inertial density="${rho_s}" r_out="${ro}" r_in="0" length="${tc}" z0="${-tc}"/>
    <xacro:tube_visual r="${ro}" length="${tc}" z0="${-tc}" material="steel"/>
  </link>

  <joint name="jaw" type="revolute">
    <parent link="gripper"/>
    <child link="jaw_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="$(arg jaw_lower)" upper="$(arg jaw_upper)"
           effort="$(arg jaw_effort)" velocity="$(arg joint_velocity)"/>
    <xacro:losses/>
  </joint>

  <joint name="jaw_mimic" type="revolute">
    <parent link="gripper"/>
    <child link="jaw_2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="${-$(arg jaw_upper)}" upper="${-$(arg jaw_lower)}"
           effort="$(arg jaw_effort)" velocity="$(arg joint_velocity)"/>
    <mimic joint="jaw" multiplier="-1" offset="0"/>
  </joint>

  <xacro:macro name="jaw_link" params="name side">
    <link name="${name}">
      <xacro:box_inertial density="${rho_s}" sx="${hj}" sy="${wj}" sz="${lj}" xc="${side*hj/2}" zc="${lj/2}"/>
      <visual>
        <origin xyz="${side*hj/2} 0 ${lj/2}" rpy="0 0 0"/>
        <geometry><box size="${hj} ${wj} ${lj}"/></geometry>
        <material name="jaw_gold"/>
      </visual>
      <collision>
        <origin xyz="${side*hj/2} 0 ${lj/2}" rpy="0 0 0"/>
        <geometry><box size="${hj} ${wj} ${lj}"/></geometry>
      </collision>
    </link>
  </xacro:macro>
  <xacro:jaw_link name="jaw_1" side="1"/>
  <xacro:jaw_link name="jaw_2" side="-1"/>

  <!-- The tool centre point, between the jaw tips. -->
  <joint name="gripper_to_tip" type="fixed">
    <parent link="gripper"/>
    <child link="tip"/>
    <origin xyz="0 0 ${lj}" rpy="0 0 0"/>
  </joint>
  <link name="tip">
    <visual>
      <geometry><sphere radius="0.0008"/></geometry>
      <material name="tip_red"/>
    </visual>
  </link>

  <xacro:servo joint="roll"/>
  <xacro:servo joint="wrist_pitch"/>
  <xacro:servo joint="wrist_yaw"/>
  <xacro:servo joint="jaw"/>
</robot>
