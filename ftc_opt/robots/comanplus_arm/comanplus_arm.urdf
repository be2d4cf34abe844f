<?xml version="1.0"?>
<!--
  comanplus_arm: the 7-DoF left arm of IIT's COMAN+ (COGIMON) humanoid, the robot of
  Lee, Tsagarakis, Ott, Lee (RA-L 2022), with its ball hand, the torso welded to the world.

  Extracted from github.com/ADVRHumanoids/iit-cogimon-ros-pkg, package cogimon_urdf:
    arm (links, joints, limits, efforts, velocities, damping, inertials):
      master ad3653ce5fb2959f3098fa17144a848ca95d11bb, urdf/parts/arms_macro.urdf.xacro,
      macro left_arm, instantiated in urdf/parts/arms.urdf.xacro with the joint names
      LShSag LShLat LShYaw LElbj LForearmPlate LWrj1 LWrj2 (identical on branch ball_hands);
    torso link DWYTorso: master, urdf/parts/torso.urdf.xacro;
    ball hand LBall: branch ball_hands 1a71870bc1d42d9c4de780b9379adfaaf3e76798,
      urdf/parts/ball_endeff.urdf.xacro.
  xacro units converted: mmTom = 0.001, mm2Tom2 = 1e-6 (urdf/conversions.urdf.xacro).
  Source meshes replaced by primitives (visual = collision); the inertials are the source's.

  World = DWYTorso frame (COGIMON torso after WaistYaw; x forward, y left, z up; at zero
  waist angles parallel to the pelvis, origin 0.23165 m above and 0.0420957 m behind it).
  q = 0: the arm hangs down; LShLat = 0 is its lower limit (arm against the body side).
  End effector: hand_center = centre of the ball hand (paper: "the center of the
  ball-shaped hand"). See ../README.md for the source of every number.
-->
<robot name="comanplus_arm">
  <!-- MuJoCo-only import options (ignored by other URDF parsers) -->
  <mujoco>
    <compiler fusestatic="false" discardvisual="true" balanceinertia="false"/>
  </mujoco>

  <material name="dark_grey"><color rgba="0.18 0.19 0.21 1"/></material>
  <material name="green"><color rgba="0.2 0.5 0.3 1"/></material>
  <material name="light_grey"><color rgba="0.6 0.6 0.6 1"/></material>

  <!-- fixed root link (welded to the world, origin = world origin): COGIMON DWYTorso, parts/torso.urdf.xacro (inertial as in the source; it does not enter the arm dynamics) -->
  <link name="DWYTorso">
    <inertial>
      <origin xyz="-0.059646212 0.0014305062 0.042741527" rpy="0 0 0"/>
      <mass value="12.512295"/>
      <inertia ixx="0.21021617" ixy="-0.00015527214" ixz="-0.050216602" iyy="0.19982996" iyz="-0.00029204792" izz="0.14025094"/>
    </inertial>
    <visual>
      <origin xyz="-0.045 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.2 0.24 0.3"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.045 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.2 0.24 0.3"/></geometry>
    </collision>
  </link>

  <!-- LShSag: arms_macro.urdf.xacro, macro left_arm, joint ${joint1_name} -->
  <joint name="LShSag" type="revolute">
    <parent link="DWYTorso"/>
    <child link="LShp"/>
    <origin xyz="0.0457475 0.169137 0.155126" rpy="0.174533 0 -0.5235988"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.352" upper="1.603" effort="140" velocity="6.283"/>
    <dynamics damping="3" friction="0"/>
  </joint>

  <!-- COGIMON LShp, arms_macro.urdf.xacro, macro left_arm (inertial as in the source; geometry: primitives, not the source meshes) -->
  <link name="LShp">
    <inertial>
      <origin xyz="-0.0074457212 0.03410796 0.00010978102" rpy="0 0 0"/>
      <mass value="1.9628675"/>
      <inertia ixx="0.0053547717" ixy="0.00036428926" ixz="1.5089568e-05" iyy="0.0033923328" iyz="5.5692312e-05" izz="0.0068921413"/>
    </inertial>
    <visual>
      <origin xyz="0 0.03 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.045" length="0.08"/></geometry>
      <material name="green"/>
    </visual>
    <collision>
      <origin xyz="0 0.03 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.045" length="0.08"/></geometry>
    </collision>
  </link>

  <!-- LShLat: arms_macro.urdf.xacro, macro left_arm, joint ${joint2_name} -->
  <joint name="LShLat" type="revolute">
    <parent link="LShp"/>
    <child link="LShr"/>
    <origin xyz="-0.09015 0.062 0" rpy="-0.1745327 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="3.517" effort="140" velocity="6.283"/>
    <dynamics damping="3" friction="0"/>
  </joint>

  <!-- COGIMON LShr, arms_macro.urdf.xacro, macro left_arm (inertial as in the source; geometry: primitives, not the source meshes) -->
  <link name="LShr">
    <inertial>
      <origin xyz="0.058142302 5.7450803e-05 -0.077477683" rpy="0 0 0"/>
      <mass value="1.8595811"/>
      <inertia ixx="0.013776643" ixy="3.7788675e-05" ixz="0.0037690171" iyy="0.015677464" iyz="-9.4893549e-06" izz="0.0046317657"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.09015 0 -0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.17"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0.09015 0 -0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.17"/></geometry>
    </collision>
  </link>

  <!-- LShYaw: arms_macro.urdf.xacro, macro left_arm, joint ${joint3_name} -->
  <joint name="LShYaw" type="revolute">
    <parent link="LShr"/>
    <child link="LShy"/>
    <origin xyz="0.09015 0 -0.21815" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.55" upper="2.55" effort="120" velocity="6.283"/>
    <dynamics damping="3" friction="0"/>
  </joint>

  <!-- COGIMON LShy, arms_macro.urdf.xacro, macro left_arm (inertial as in the source; geometry: primitives, not the source meshes) -->
  <link name="LShy">
    <inertial>
      <origin xyz="0.014625194 0.0008172672 -0.028333545" rpy="0 0 0"/>
      <mass value="1.6678109"/>
      <inertia ixx="0.0064480435" ixy="-0.00015639093" ixz="0.0012205359" iyy="0.0073372077" iyz="8.9941532e-05" izz="0.0036738448"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.06"/></geometry>
      <material name="green"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.06"/></geometry>
    </collision>
  </link>

  <!-- LElbj: arms_macro.urdf.xacro, macro left_arm, joint ${joint4_name} -->
  <joint name="LElbj" type="revolute">
    <parent link="LShy"/>
    <child link="LElb"/>
    <origin xyz="0.045 0.05515 -0.074" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.492" upper="0.298" effort="120" velocity="6.283"/>
    <dynamics damping="3" friction="0"/>
  </joint>

  <!-- COGIMON LElb, arms_macro.urdf.xacro, macro left_arm (inertial as in the source; geometry: primitives, not the source meshes) -->
  <link name="LElb">
    <inertial>
      <origin xyz="-0.0076833067 -0.040302205 -0.043492779" rpy="0 0 0"/>
      <mass value="1.3157289"/>
      <inertia ixx="0.004330394" ixy="-0.00011737391" ixz="-0.00041923199" iyy="0.0038539919" iyz="-0.00079573038" izz="0.0017594689"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1"/></geometry>
    </collision>
    <visual>
      <origin xyz="-0.015 -0.05515 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.07"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.015 -0.05515 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.07"/></geometry>
    </collision>
  </link>

  <!-- LForearmPlate: arms_macro.urdf.xacro, macro left_arm, joint ${joint5_name} -->
  <joint name="LForearmPlate" type="revolute">
    <parent link="LElb"/>
    <child link="LForearm"/>
    <origin xyz="-0.015 -0.05515 -0.095" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.55" upper="2.55" effort="35" velocity="6.283"/>
    <dynamics damping="0.03" friction="0"/>
  </joint>

  <!-- COGIMON LForearm, arms_macro.urdf.xacro, macro left_arm (inertial as in the source; geometry: primitives, not the source meshes) -->
  <link name="LForearm">
    <inertial>
      <origin xyz="-0.00011079615 0.011590836 -0.07816026" rpy="0 0 0"/>
      <mass value="1.4908547"/>
      <inertia ixx="0.0085692128" ixy="1.7856252e-05" ixz="1.9379365e-05" iyy="0.0077454159" iyz="-0.00032860094" izz="0.0027441921"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.12"/></geometry>
      <material name="green"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.12"/></geometry>
    </collision>
  </link>

  <!-- LWrj1: arms_macro.urdf.xacro, macro left_arm, joint ${joint6_name} -->
  <joint name="LWrj1" type="revolute">
    <parent link="LForearm"/>
    <child link="LWrMot2"/>
    <origin xyz="0 0.049 -0.156" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.562" upper="1.478" effort="35" velocity="6.283"/>
    <dynamics damping="0.03" friction="0"/>
  </joint>

  <!-- COGIMON LWrMot2, arms_macro.urdf.xacro, macro left_arm (inertial as in the source; geometry: primitives, not the source meshes) -->
  <link name="LWrMot2">
    <inertial>
      <origin xyz="-4.6502396e-06 -0.038014094 -0.069926878" rpy="0 0 0"/>
      <mass value="1.1263612"/>
      <inertia ixx="0.0051871784" ixy="2.724437e-05" ixz="2.2833496e-06" iyy="0.0048037789" iyz="-0.00072165653" izz="0.0012771388"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.035" length="0.08"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.035" length="0.08"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.049 -0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.09"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 -0.049 -0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.09"/></geometry>
    </collision>
  </link>

  <!-- LWrj2: arms_macro.urdf.xacro, macro left_arm, joint ${joint7_name} -->
  <joint name="LWrj2" type="revolute">
    <parent link="LWrMot2"/>
    <child link="LWrMot3"/>
    <origin xyz="0 -0.049 -0.174" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.55" upper="2.55" effort="20" velocity="6.283"/>
    <dynamics damping="0.03" friction="0"/>
  </joint>

  <!-- COGIMON LWrMot3, arms_macro.urdf.xacro, macro left_arm (inertial as in the source; geometry: primitives, not the source meshes) -->
  <link name="LWrMot3">
    <inertial>
      <origin xyz="0 0 0.03127057" rpy="0 0 0"/>
      <mass value="0.27966428"/>
      <inertia ixx="0.00014415192" ixy="9.8651826e-08" ixz="0" iyy="0.0001441701" iyz="0" izz="6.0500616e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.021" length="0.011"/></geometry>
      <material name="green"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.021" length="0.011"/></geometry>
    </collision>
  </link>

  <!-- l_wrist (massless in the ball-hand configuration) and the ball hand LBall:
       ball_hands branch, cogimon_urdf/urdf/parts/ball_endeff.urdf.xacro -->
  <link name="l_wrist"/>
  <joint name="l_wrist_joint" type="fixed">
    <parent link="LWrMot3"/>
    <child link="l_wrist"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="l_handj" type="fixed">
    <parent link="l_wrist"/>
    <child link="LBall"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <!-- COGIMON LBall (ball hand, 1.27 kg), ball_endeff.urdf.xacro; its origin is the ball centre (the source's l_ball_tip* frames are 0.07 m from it) -->
  <link name="LBall">
    <inertial>
      <origin xyz="-1.0072498e-05 3.7590658e-05 0.019772332" rpy="0 0 0"/>
      <mass value="1.27"/>
      <inertia ixx="0.0023061092" ixy="2.9181758e-07" ixz="-2.1246684e-07" iyy="0.0023053155" iyz="7.9290978e-07" izz="0.0030675616"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.071"/></geometry>
      <material name="light_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.071"/></geometry>
    </collision>
  </link>

  <!-- end-effector frame (added, massless): the centre of the ball hand = LBall origin -->
  <link name="hand_center"/>
  <joint name="hand_center_joint" type="fixed">
    <parent link="LBall"/>
    <child link="hand_center"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
