<?xml version="1.0"?>
<!-- The planar elbow manipulator of the paper's Section V (builtin "paper_two_link") as URDF:
     l1 = l2 = 1 m, m1 = m2 = 1 kg at mid-links, I1 = I2 = 0.0833 kg m^2 about the centre of
     mass, motor 2 of 0.5 kg at the elbow, the payload at the tip. The planar model has q1 from
     the horizontal and gravity along -y of its plane: the plane here is the x-y plane of
     "base", which the fixed joint "vertical" turns upright (roll pi/2: base y is world z), so
     the default gravity [0, 0, -9.81] of the world frame acts along -y of the plane. Effort
     limits are the paper's torque limits. Simulate it with
       [robot]  urdf = "planar_two_link.urdf"  and  [robot.payload]  link = "tip". -->
<robot name="planar_two_link">
  <link name="world"/>
  <joint name="vertical" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="base"/>
  <joint name="joint1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 0 1"/>
    <limit effort="200" velocity="10"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.0833" iyz="0" izz="0.0833"/>
    </inertial>
  </link>
  <joint name="motor2_mount" type="fixed">
    <parent link="link1"/>
    <child link="motor2"/>
    <origin xyz="1 0 0"/>
  </joint>
  <link name="motor2">
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="80" velocity="10"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.0833" iyz="0" izz="0.0833"/>
    </inertial>
  </link>
  <joint name="tip_mount" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="1 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
