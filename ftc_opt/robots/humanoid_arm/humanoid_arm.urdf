<?xml version="1.0"?>
<!--
  humanoid_arm: a 7-DoF human-sized torque-controlled arm laid out like the COMAN+
  left arm used in Lee, Tsagarakis, Ott, Lee (RA-L 2022), hanging from a fixed torso.

  Numbers are taken from the left arm (arm1_*, j_arm1_*) of the IIT Centauro robot in
  example-robot-data (centauro_description/urdf/centauro.urdf), re-laid with all joint
  frames aligned (rpy = 0) and all joint axes on one vertical line at q = 0; the seventh
  joint (wrist_yaw, about the hand axis) is added between Centauro's wrist-pitch link
  and a ball hand. See ../README.md for the source of every number.

  Conventions (world = torso frame: x forward, y left, z up):
    q = 0: arm hangs straight down (-z) from the shoulder at (0, 0.2, 0.4).
    shoulder_pitch (+y): negative = forward flexion.
    shoulder_roll  (+x): positive = abduction (hand moves to +y, away from the body).
    elbow_pitch    (+y): negative = flexion; wrist_pitch (+y).
    shoulder_yaw, forearm_yaw, wrist_yaw (+z): about the segment's long axis.
  The end-effector frame is the link hand_center (centre of the ball hand).
-->
<robot name="humanoid_arm">
  <!-- MuJoCo-only import options (ignored by other URDF parsers): keep the fixed
       hand_center frame as its own body instead of fusing it into the hand. -->
  <mujoco>
    <compiler fusestatic="false" discardvisual="true" balanceinertia="false"/>
  </mujoco>

  <material name="dark_grey"><color rgba="0.18 0.19 0.21 1"/></material>
  <material name="orange"><color rgba="0.63 0.50 0.34 1"/></material>
  <material name="light_grey"><color rgba="0.6 0.6 0.6 1"/></material>

  <!-- fixed root link (welded to the world); mass/inertia of Centauro torso_2, COM at the box centre -->
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <mass value="12.553731"/>
      <inertia ixx="0.063643392" ixy="8.939e-05" ixz="-0.00086873" iyy="0.02680235" iyz="-4.657e-05" izz="0.04743015"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><box size="0.2 0.24 0.45"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><box size="0.2 0.24 0.45"/></geometry>
    </collision>
  </link>
  <!-- j_arm1_1 of Centauro; axis = world y (lateral) -->
  <joint name="shoulder_pitch" type="revolute">
    <parent link="torso"/>
    <child link="shoulder_pitch_link"/>
    <origin xyz="0 0.138 0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.312" upper="1.615" effort="147.0" velocity="3.86"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <!-- Centauro arm1_1 (mass, inertia; COM lateral offset 0.0341 along the pitch axis kept, x/z offsets zeroed) -->
  <link name="shoulder_pitch_link">
    <inertial>
      <origin xyz="0 0.03410796 0" rpy="0 0 0"/>
      <mass value="1.9628675"/>
      <inertia ixx="0.0053547717" ixy="0.00036428926" ixz="1.5089568e-05" iyy="0.0033923328" iyz="5.5692312e-05" izz="0.0068921413"/>
    </inertial>
    <visual>
      <origin xyz="0 0.031 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.05"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0.031 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.05"/></geometry>
    </collision>
  </link>
  <!-- j_arm1_2 of Centauro (0.062 m lateral offset as in Centauro); axis = world x (forward) -->
  <joint name="shoulder_roll" type="revolute">
    <parent link="shoulder_pitch_link"/>
    <child link="shoulder_roll_link"/>
    <origin xyz="0 0.062 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="3.431" effort="147.0" velocity="3.86"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <!-- Centauro arm1_2: shoulder block and upper half of the upper arm (COM on the arm axis) -->
  <link name="shoulder_roll_link">
    <inertial>
      <origin xyz="0 0 -0.077477683" rpy="0 0 0"/>
      <mass value="1.8595811"/>
      <inertia ixx="0.013776643" ixy="3.7788675e-05" ixz="0.0037690171" iyy="0.015677464" iyz="-9.4893549e-06" izz="0.0046317657"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.15"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.15"/></geometry>
    </collision>
  </link>
  <!-- j_arm1_3 of Centauro (0.21815 m below the shoulder); axis = upper-arm long axis -->
  <joint name="shoulder_yaw" type="revolute">
    <parent link="shoulder_roll_link"/>
    <child link="shoulder_yaw_link"/>
    <origin xyz="0 0 -0.21815" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.552" upper="2.566" effort="147.0" velocity="6.06"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <!-- Centauro arm1_3: lower upper arm down to the elbow (COM on the arm axis) -->
  <link name="shoulder_yaw_link">
    <inertial>
      <origin xyz="0 0 -0.028333545" rpy="0 0 0"/>
      <mass value="1.6678109"/>
      <inertia ixx="0.0064480435" ixy="-0.00015639093" ixz="0.0012205359" iyy="0.0073372077" iyz="8.9941532e-05" izz="0.0036738448"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.05"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.05"/></geometry>
    </collision>
  </link>
  <!-- j_arm1_4 of Centauro (0.074 m below shoulder_yaw; upper arm 0.292 m); axis = y -->
  <joint name="elbow_pitch" type="revolute">
    <parent link="shoulder_yaw_link"/>
    <child link="elbow_link"/>
    <origin xyz="0 0 -0.074" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.465" upper="0.35" effort="147.0" velocity="6.06"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <!-- Centauro arm1_4: elbow housing (COM on the forearm axis) -->
  <link name="elbow_link">
    <inertial>
      <origin xyz="0 0 -0.043492779" rpy="0 0 0"/>
      <mass value="1.3157289"/>
      <inertia ixx="0.004330394" ixy="-0.00011737391" ixz="-0.00041923199" iyy="0.0038539919" iyz="-0.00079573038" izz="0.0017594689"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.08"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.05"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.08"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.05"/></geometry>
    </collision>
  </link>
  <!-- j_arm1_5 of Centauro (0.095 m below the elbow); axis = forearm long axis -->
  <joint name="forearm_yaw" type="revolute">
    <parent link="elbow_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 0 -0.095" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.569" upper="2.562" effort="55.0" velocity="11.72"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <!-- Centauro arm1_5: forearm (COM on the forearm axis) -->
  <link name="forearm_link">
    <inertial>
      <origin xyz="0 0 -0.07816026" rpy="0 0 0"/>
      <mass value="1.4908547"/>
      <inertia ixx="0.0085692128" ixy="1.7856252e-05" ixz="1.9379365e-05" iyy="0.0077454159" iyz="-0.00032860094" izz="0.0027441921"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.14"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.14"/></geometry>
    </collision>
  </link>
  <!-- j_arm1_6 of Centauro (0.156 m below forearm_yaw; forearm 0.251 m); axis = y -->
  <joint name="wrist_pitch" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_pitch_link"/>
    <origin xyz="0 0 -0.156" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.529" upper="1.509" effort="55.0" velocity="11.72"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <!-- Centauro arm1_6: wrist-pitch link, here also housing the added wrist-yaw drive (COM on the hand axis) -->
  <link name="wrist_pitch_link">
    <inertial>
      <origin xyz="0 0 -0.069926878" rpy="0 0 0"/>
      <mass value="1.1263612"/>
      <inertia ixx="0.0051871784" ixy="2.724437e-05" ixz="2.2833496e-06" iyy="0.0048037789" iyz="-0.00072165653" izz="0.0012771388"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.03" length="0.07"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.07"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.03" length="0.07"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.07"/></geometry>
    </collision>
  </link>
  <!-- ADDED seventh joint (Centauro has none): roll about the hand axis, 0.075 m below wrist_pitch -->
  <joint name="wrist_yaw" type="revolute">
    <parent link="wrist_pitch_link"/>
    <child link="hand"/>
    <origin xyz="0 0 -0.075" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.569" upper="2.562" effort="20.0" velocity="11.72"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <!-- ball hand: solid sphere r = 0.05 m, Centauro ball1 mass scaled by volume (1.27 kg x (0.05/0.071)^3) -->
  <link name="hand">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.44"/>
      <inertia ixx="0.00044" ixy="0" ixz="0" iyy="0.00044" iyz="0" izz="0.00044"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="light_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <!-- end-effector frame: centre of the ball hand (massless) -->
  <link name="hand_center"/>
  <joint name="hand_center_joint" type="fixed">
    <parent link="hand"/>
    <child link="hand_center"/>
    <origin xyz="0 0 -0.05" rpy="0 0 0"/>
  </joint>
</robot>
