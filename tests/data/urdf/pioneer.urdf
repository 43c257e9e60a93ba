<?xml version="1.0"?>
<!-- A Pioneer-3DX-like base, written for wmr-sym's tests from the P3-DX's published figures
     (9 kg robot, 195 mm x 47.5 mm drive wheels, ~0.33 m wheel separation, rear caster,
     batteries at the back), with the centre of mass 0.10 m behind the axle. Every wheel axis
     is exactly lateral (the right one points -y) and every wheel tensor is diagonal, so the
     importer leaves nothing out; the battery is yawed 0.3 rad on a tray without inertia (two
     fixed joints deep), the caster wheel is rolled by pi/2, and a sonar ring hangs from
     base_footprint, the platform's parent. -->
<robot name="pioneer3dx_like">
  <link name="base_footprint"/>

  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.0975" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <inertial>
      <origin xyz="-0.1 0 0.08" rpy="0 0 0"/>
      <mass value="6.5"/>
      <inertia ixx="0.109" ixy="0" ixz="0" iyy="0.1425" iyz="0" izz="0.1907"/>
    </inertial>
    <collision>
      <origin xyz="-0.1 0 0.08" rpy="0 0 0"/>
      <geometry><box size="0.455 0.381 0.237"/></geometry>
    </collision>
  </link>

  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="left_wheel"/>
    <origin xyz="0 0.165 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="left_wheel">
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="0.0012823" ixy="0" ixz="0" iyy="0.0023766" iyz="0" izz="0.0012823"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0975" length="0.0475"/></geometry>
    </collision>
  </link>

  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="right_wheel"/>
    <origin xyz="0 -0.165 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
  </joint>
  <link name="right_wheel">
    <inertial>
      <mass value="0.5"/>
      <inertia ixx="0.0012823" ixy="0" ixz="0" iyy="0.0023766" iyz="0" izz="0.0012823"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0975" length="0.0475"/></geometry>
    </visual>
  </link>

  <joint name="battery_tray_joint" type="fixed">
    <parent link="base_link"/>
    <child link="battery_tray"/>
    <origin xyz="-0.14 0 0.05" rpy="0 0 0"/>
  </joint>
  <link name="battery_tray"/>
  <joint name="battery_joint" type="fixed">
    <parent link="battery_tray"/>
    <child link="battery"/>
    <origin xyz="0 0.06 0" rpy="0 0 0.3"/>
  </joint>
  <link name="battery">
    <inertial>
      <mass value="2.1"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.005"/>
    </inertial>
  </link>

  <joint name="caster_swivel_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_swivel"/>
    <origin xyz="-0.2 0 -0.03" rpy="0 0 0"/>
  </joint>
  <link name="caster_swivel">
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="caster_wheel_joint" type="fixed">
    <parent link="caster_swivel"/>
    <child link="caster_wheel"/>
    <origin xyz="-0.025 0 -0.03" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="caster_wheel">
    <inertial>
      <mass value="0.15"/>
      <inertia ixx="0.000063" ixy="0" ixz="0" iyy="0.000063" iyz="0" izz="0.000105"/>
    </inertial>
    <collision>
      <geometry><cylinder radius="0.0375" length="0.03"/></geometry>
    </collision>
  </link>

  <joint name="sonar_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="front_sonar"/>
    <origin xyz="0.14 0 0.2" rpy="0 0 0"/>
  </joint>
  <link name="front_sonar">
    <inertial>
      <mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0003"/>
    </inertial>
  </link>
</robot>
