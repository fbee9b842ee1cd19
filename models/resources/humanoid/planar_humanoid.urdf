<?xml version="1.0"?>
<!--
  planar_humanoid.urdf: a human-sized humanoid for sagittal-plane push recovery.

  Body: height H = 1.76 m, mass m = 76 kg (Table I of Aftab, Robert, Wieber 2012).
  Segments from Winter, "Biomechanics and Motor Control of Human Movement" (4th ed.),
  Table 4.1 (Dempster's data via Miller & Nelson; Plagenhoef) and Fig 4.1 (segment
  lengths as fractions of H). Per segment: mass fraction of m; CoM from the proximal
  joint as a fraction of the segment length L; radius of gyration about the CoM, rho L.

    segment  joints (heights)            mass        L (m)     CoM from proximal    rho
    trunk    hip 0.530 H -> shoulder     0.678 m =   0.288 H   0.626 L = 0.317307   (see
             0.818 H (HAT: head, arms,   51.528 kg   = 0.50688   above the hip       below)
             trunk, pelvis)
    thigh    hip -> knee 0.285 H         0.100 m =   0.245 H   0.433 L = 0.186710   0.323
                                         7.6 kg      = 0.4312    below the hip
    shank    knee -> ankle 0.039 H       0.0465 m =  0.246 H   0.433 L = 0.187472   0.302
                                         3.534 kg    = 0.43296   below the knee
    foot     ankle -> ball of the foot   0.0145 m =  0.150557  0.50 L               0.475
                                         1.102 kg

  Sum of the masses: 51.528 + 2 (7.6 + 3.534 + 1.102) = 76 kg. Standing straight (every
  joint at zero) the whole-body CoM is 1.027 m high (0.5835 H); Table I's h = 0.575 H =
  1.012 m, 15 mm lower: the table's fractions are kept as published.

  Foot: length 0.268 m (0.152 H, Table I), width 0.0968 m (0.055 H), ankle 0.06864 m
  (0.039 H) above the sole and 0.067 m (0.25 of the foot) in front of the heel. Winter's
  foot segment runs from the lateral malleolus to the head of metatarsal II; we put that
  head (the ball of the foot) on the sole at 0.75 of the foot from the heel, so the foot's
  CoM is half-way down and above the middle of the sole: (0.067, 0, -0.03432) from the
  ankle, and L = hypot(0.134, 0.06864) = 0.150557 m.

  Trunk inertia: Dempster's HAT has rho = 0.496 L about its CoM, i.e. 3.257 kg m^2 about
  the CoM and 3.257 + 51.528 * 0.317307^2 = 8.445 kg m^2 about the hip's pitch axis.
  Table I's j = 8 kg m^2 is the inertia of the trunk turning about the hip (the flywheel
  of the hip strategy), so the model takes j about the hip axis exactly:
  Iyy about the CoM = 8 - 51.528 * 0.317307^2 = 2.811969 kg m^2 (rho = 0.461 L).

  Inertias about the other axes are used only by a 3D version: the transverse one equals
  the sagittal one; the longitudinal one is that of a solid cylinder of the collision
  radius (trunk 0.13 m, thigh 0.07 m, shank 0.05 m, foot: half its width, about x).

  Frames: x forward, y left, z up. Every body frame is at its proximal joint: trunk at
  the middle of the two hip centres (0.084 m = 0.191 H / 4 either side, a quarter of
  Winter's hip width), thigh at the hip, shank at the knee, foot at the ankle. Every
  joint turns about +y: a positive angle pitches the child's top forward relative to the
  parent. Hence hip flexion (knee forward of the trunk) is negative, knee flexion is
  positive, ankle plantar flexion is positive.

  Joint limits (rad): hip [-2.1, 1.1]: flexion 120 deg; the extension of 63 deg stands
  for hip (about 20-30 deg) plus lumbar-spine extension, which the one-piece HAT lumps
  into the hip, and covers Table I's theta_min = -pi/3 with vertical legs. Knee [0, 2.4]:
  no hyperextension, 137 deg of flexion. Ankle [-0.35, 0.87]: 20 deg of dorsiflexion,
  50 deg of plantar flexion (common clinical ranges of motion).

  Torque limits (N m): hip 190 (Table I; balance_mpc.models.humanoid sets it from
  BodyParameters.hip_torque_max_Nm). Knee 250 and ankle 200: rounded peak isometric
  torques of adult men measured by dynamometry (knee extension about 200-250 N m,
  ankle plantar flexion about 150-200 N m), symmetric because a JointActuator's
  effort limit is.

  Contact: each sole has four spheres of radius 0.01 m whose lowest points are the
  sole's corners (heel and toe, inner and outer edge), so the centre of pressure can
  move over the whole 0.268 m of the sole. The other bodies have capsules (and the
  head a sphere) so that a fall lands on the ground. Self-collisions are filtered: the
  legs pass each other in the sagittal plane.

  No file outside this package is referenced.
-->
<robot name="planar_humanoid">
  <material name="trunk"><color rgba="0.55 0.6 0.7 1"/></material>
  <material name="left_leg"><color rgba="0.3 0.5 0.8 1"/></material>
  <material name="right_leg"><color rgba="0.8 0.45 0.3 1"/></material>

  <link name="trunk">
    <inertial>
      <origin xyz="0 0 0.317307"/>
      <mass value="51.528"/>
      <inertia ixx="2.811969" iyy="2.811969" izz="0.435412" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.25344"/>
      <geometry><capsule radius="0.13" length="0.24688"/></geometry>
      <material name="trunk"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.7128"/>
      <geometry><sphere radius="0.1"/></geometry>
      <material name="trunk"/>
    </visual>
    <collision name="trunk">
      <origin xyz="0 0 0.25344"/>
      <geometry><capsule radius="0.13" length="0.24688"/></geometry>
    </collision>
    <collision name="head">
      <origin xyz="0 0 0.7128"/>
      <geometry><sphere radius="0.1"/></geometry>
    </collision>
  </link>

  <!-- ================= left leg ================= -->
  <link name="thigh_left">
    <inertial>
      <origin xyz="0 0 -0.18671"/>
      <mass value="7.6"/>
      <inertia ixx="0.147427" iyy="0.147427" izz="0.0186200" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2156"/>
      <geometry><capsule radius="0.07" length="0.2912"/></geometry>
      <material name="left_leg"/>
    </visual>
    <collision name="thigh_left">
      <origin xyz="0 0 -0.2156"/>
      <geometry><capsule radius="0.07" length="0.2912"/></geometry>
    </collision>
  </link>
  <link name="shank_left">
    <inertial>
      <origin xyz="0 0 -0.187472"/>
      <mass value="3.534"/>
      <inertia ixx="0.0604186" iyy="0.0604186" izz="0.00441750" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.21648"/>
      <geometry><capsule radius="0.05" length="0.33296"/></geometry>
      <material name="left_leg"/>
    </visual>
    <collision name="shank_left">
      <origin xyz="0 0 -0.21648"/>
      <geometry><capsule radius="0.05" length="0.33296"/></geometry>
    </collision>
  </link>
  <link name="foot_left">
    <inertial>
      <origin xyz="0.067 0 -0.03432"/>
      <mass value="1.102"/>
      <inertia ixx="0.00129078" iyy="0.00563637" izz="0.00563637" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.067 0 -0.03432"/>
      <geometry><box size="0.268 0.0968 0.06864"/></geometry>
      <material name="left_leg"/>
    </visual>
    <collision name="heel_inner_left">
      <origin xyz="-0.067 -0.0484 -0.05864"/>
      <geometry><sphere radius="0.01"/></geometry>
        <drake:proximity_properties>
          <drake:mu_dynamic value="1.0"/>
          <drake:mu_static value="1.0"/>
          <drake:point_contact_stiffness value="2e5"/>
          <drake:hunt_crossley_dissipation value="20"/>
          <drake:relaxation_time value="0.01"/>
        </drake:proximity_properties>
    </collision>
    <collision name="heel_outer_left">
      <origin xyz="-0.067 0.0484 -0.05864"/>
      <geometry><sphere radius="0.01"/></geometry>
        <drake:proximity_properties>
          <drake:mu_dynamic value="1.0"/>
          <drake:mu_static value="1.0"/>
          <drake:point_contact_stiffness value="2e5"/>
          <drake:hunt_crossley_dissipation value="20"/>
          <drake:relaxation_time value="0.01"/>
        </drake:proximity_properties>
    </collision>
    <collision name="toe_inner_left">
      <origin xyz="0.201 -0.0484 -0.05864"/>
      <geometry><sphere radius="0.01"/></geometry>
        <drake:proximity_properties>
          <drake:mu_dynamic value="1.0"/>
          <drake:mu_static value="1.0"/>
          <drake:point_contact_stiffness value="2e5"/>
          <drake:hunt_crossley_dissipation value="20"/>
          <drake:relaxation_time value="0.01"/>
        </drake:proximity_properties>
    </collision>
    <collision name="toe_outer_left">
      <origin xyz="0.201 0.0484 -0.05864"/>
      <geometry><sphere radius="0.01"/></geometry>
        <drake:proximity_properties>
          <drake:mu_dynamic value="1.0"/>
          <drake:mu_static value="1.0"/>
          <drake:point_contact_stiffness value="2e5"/>
          <drake:hunt_crossley_dissipation value="20"/>
          <drake:relaxation_time value="0.01"/>
        </drake:proximity_properties>
    </collision>
  </link>
  <frame name="sole_left" link="foot_left" xyz="0 0 -0.06864" rpy="0 0 0"/>
  <frame name="heel_left" link="foot_left" xyz="-0.067 0 -0.06864" rpy="0 0 0"/>
  <frame name="toe_left" link="foot_left" xyz="0.201 0 -0.06864" rpy="0 0 0"/>

  <joint name="hip_left" type="revolute">
    <parent link="trunk"/>
    <child link="thigh_left"/>
    <origin xyz="0 0.084 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.1" upper="1.1" effort="190"/>
  </joint>
  <joint name="knee_left" type="revolute">
    <parent link="thigh_left"/>
    <child link="shank_left"/>
    <origin xyz="0 0 -0.4312"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="2.4" effort="250"/>
  </joint>
  <joint name="ankle_left" type="revolute">
    <parent link="shank_left"/>
    <child link="foot_left"/>
    <origin xyz="0 0 -0.43296"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.35" upper="0.87" effort="200"/>
  </joint>

  <transmission name="hip_left_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="hip_left"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="hip_left"/>
  </transmission>
  <transmission name="knee_left_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="knee_left"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="knee_left"/>
  </transmission>
  <transmission name="ankle_left_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ankle_left"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="ankle_left"/>
  </transmission>

  <!-- ================= right leg ================= -->
  <link name="thigh_right">
    <inertial>
      <origin xyz="0 0 -0.18671"/>
      <mass value="7.6"/>
      <inertia ixx="0.147427" iyy="0.147427" izz="0.0186200" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2156"/>
      <geometry><capsule radius="0.07" length="0.2912"/></geometry>
      <material name="right_leg"/>
    </visual>
    <collision name="thigh_right">
      <origin xyz="0 0 -0.2156"/>
      <geometry><capsule radius="0.07" length="0.2912"/></geometry>
    </collision>
  </link>
  <link name="shank_right">
    <inertial>
      <origin xyz="0 0 -0.187472"/>
      <mass value="3.534"/>
      <inertia ixx="0.0604186" iyy="0.0604186" izz="0.00441750" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.21648"/>
      <geometry><capsule radius="0.05" length="0.33296"/></geometry>
      <material name="right_leg"/>
    </visual>
    <collision name="shank_right">
      <origin xyz="0 0 -0.21648"/>
      <geometry><capsule radius="0.05" length="0.33296"/></geometry>
    </collision>
  </link>
  <link name="foot_right">
    <inertial>
      <origin xyz="0.067 0 -0.03432"/>
      <mass value="1.102"/>
      <inertia ixx="0.00129078" iyy="0.00563637" izz="0.00563637" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.067 0 -0.03432"/>
      <geometry><box size="0.268 0.0968 0.06864"/></geometry>
      <material name="right_leg"/>
    </visual>
    <collision name="heel_inner_right">
      <origin xyz="-0.067 0.0484 -0.05864"/>
      <geometry><sphere radius="0.01"/></geometry>
        <drake:proximity_properties>
          <drake:mu_dynamic value="1.0"/>
          <drake:mu_static value="1.0"/>
          <drake:point_contact_stiffness value="2e5"/>
          <drake:hunt_crossley_dissipation value="20"/>
          <drake:relaxation_time value="0.01"/>
        </drake:proximity_properties>
    </collision>
    <collision name="heel_outer_right">
      <origin xyz="-0.067 -0.0484 -0.05864"/>
      <geometry><sphere radius="0.01"/></geometry>
        <drake:proximity_properties>
          <drake:mu_dynamic value="1.0"/>
          <drake:mu_static value="1.0"/>
          <drake:point_contact_stiffness value="2e5"/>
          <drake:hunt_crossley_dissipation value="20"/>
          <drake:relaxation_time value="0.01"/>
        </drake:proximity_properties>
    </collision>
    <collision name="toe_inner_right">
      <origin xyz="0.201 0.0484 -0.05864"/>
      <geometry><sphere radius="0.01"/></geometry>
        <drake:proximity_properties>
          <drake:mu_dynamic value="1.0"/>
          <drake:mu_static value="1.0"/>
          <drake:point_contact_stiffness value="2e5"/>
          <drake:hunt_crossley_dissipation value="20"/>
          <drake:relaxation_time value="0.01"/>
        </drake:proximity_properties>
    </collision>
    <collision name="toe_outer_right">
      <origin xyz="0.201 -0.0484 -0.05864"/>
      <geometry><sphere radius="0.01"/></geometry>
        <drake:proximity_properties>
          <drake:mu_dynamic value="1.0"/>
          <drake:mu_static value="1.0"/>
          <drake:point_contact_stiffness value="2e5"/>
          <drake:hunt_crossley_dissipation value="20"/>
          <drake:relaxation_time value="0.01"/>
        </drake:proximity_properties>
    </collision>
  </link>
  <frame name="sole_right" link="foot_right" xyz="0 0 -0.06864" rpy="0 0 0"/>
  <frame name="heel_right" link="foot_right" xyz="-0.067 0 -0.06864" rpy="0 0 0"/>
  <frame name="toe_right" link="foot_right" xyz="0.201 0 -0.06864" rpy="0 0 0"/>

  <joint name="hip_right" type="revolute">
    <parent link="trunk"/>
    <child link="thigh_right"/>
    <origin xyz="0 -0.084 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.1" upper="1.1" effort="190"/>
  </joint>
  <joint name="knee_right" type="revolute">
    <parent link="thigh_right"/>
    <child link="shank_right"/>
    <origin xyz="0 0 -0.4312"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="2.4" effort="250"/>
  </joint>
  <joint name="ankle_right" type="revolute">
    <parent link="shank_right"/>
    <child link="foot_right"/>
    <origin xyz="0 0 -0.43296"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.35" upper="0.87" effort="200"/>
  </joint>

  <transmission name="hip_right_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="hip_right"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="hip_right"/>
  </transmission>
  <transmission name="knee_right_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="knee_right"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="knee_right"/>
  </transmission>
  <transmission name="ankle_right_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ankle_right"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="ankle_right"/>
  </transmission>

  <drake:collision_filter_group name="humanoid_bodies">
    <drake:member link="trunk"/>
    <drake:member link="thigh_left"/>
    <drake:member link="shank_left"/>
    <drake:member link="foot_left"/>
    <drake:member link="thigh_right"/>
    <drake:member link="shank_right"/>
    <drake:member link="foot_right"/>
    <drake:ignored_collision_filter_group name="humanoid_bodies"/>
  </drake:collision_filter_group>
</robot>
