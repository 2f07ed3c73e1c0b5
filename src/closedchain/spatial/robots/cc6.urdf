<?xml version="1.0" encoding="UTF-8"?>
<!--
  cc6: a small six-joint arm of the closedchain project's own design, shaped like the common industrial
  "UR-type" arm (shoulder pan, shoulder lift, elbow, three wrist joints; reach about 0.8 m, total moving
  mass about 12 kg). Every link is modelled as a solid cylinder: inertia m r^2 / 2 about its axis and
  m (3 r^2 + L^2) / 12 across it. Part of closedchain, under the project's MIT licence (see README.md here).

  At q = 0 the arm points straight up (+z of base_link). The grasp frame is tool0, fixed 4 cm beyond the
  flange, with its z axis along wrist_3's y axis.
-->
<robot name="cc6">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00411667" ixy="0" ixz="0" iyy="0.00411667" iyz="0" izz="0.0049"/>
    </inertial>
  </link>

  <joint name="shoulder_pan" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185" upper="6.283185" effort="150" velocity="3.14"/>
    <dynamics damping="0.8"/>
  </joint>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0.04 0" rpy="0 0 0"/>
      <mass value="3.2"/>
      <inertia ixx="0.00970667" ixy="0" ixz="0" iyy="0.00576" iyz="0" izz="0.00970667"/>
    </inertial>
  </link>

  <joint name="shoulder_lift" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0.13 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185" upper="6.283185" effort="150" velocity="3.14"/>
    <dynamics damping="0.8"/>
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0 0 0.18" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.046225" ixy="0" ixz="0" iyy="0.046225" iyz="0" izz="0.00605"/>
    </inertial>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 -0.11 0.36" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141593" upper="3.141593" effort="150" velocity="3.14"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <!-- the tube leans 3 degrees towards the wrist offset -->
      <origin xyz="0 0.005 0.15" rpy="-0.05 0 0"/>
      <mass value="2.2"/>
      <inertia ixx="0.0176138" ixy="0" ixz="0" iyy="0.0176138" iyz="0" izz="0.0022275"/>
    </inertial>
  </link>

  <joint name="wrist_1" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0 0 0.30" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185" upper="6.283185" effort="28" velocity="6.28"/>
    <dynamics damping="0.2"/>
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0.05 0" rpy="0 0 0"/>
      <mass value="1.1"/>
      <inertia ixx="0.00176" ixy="0" ixz="0" iyy="0.00088" iyz="0" izz="0.00176"/>
    </inertial>
  </link>

  <joint name="wrist_2" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0.10 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185" upper="6.283185" effort="28" velocity="6.28"/>
    <dynamics damping="0.2"/>
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.1"/>
      <inertia ixx="0.00176" ixy="0" ixz="0" iyy="0.00176" iyz="0" izz="0.00088"/>
    </inertial>
  </link>

  <joint name="wrist_3" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185" upper="6.283185" effort="28" velocity="6.28"/>
    <dynamics damping="0.2"/>
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0.03 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000303125" ixy="0" ixz="0" iyy="0.00030625" iyz="0" izz="0.000303125"/>
    </inertial>
  </link>

  <!-- the tool flange is a separate link on a fixed joint; the loader merges it into wrist_3_link -->
  <joint name="flange_fixed" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0.06 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <link name="flange">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="8.95833e-05" ixy="0" ixz="0" iyy="8.95833e-05" iyz="0" izz="0.0001125"/>
    </inertial>
  </link>

  <joint name="tool0_fixed" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
  </joint>
  <!-- a frame without a body: the grasp frame -->
  <link name="tool0"/>
</robot>
