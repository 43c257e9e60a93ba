<?xml version="1.0"?>
<!-- A four-wheeled skid-steer base (Husky-like proportions): four continuous wheel joints,
     two per side, which the importer refuses in one line as a skid-steer (its wheels slip
     sideways when it turns: the rolling model does not hold). -->
<robot name="skid4">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.1"/><mass value="30"/>
      <inertia ixx="0.6" ixy="0" ixz="0" iyy="1.7" iyz="0" izz="2.0"/></inertial>
  </link>
  <joint name="front_left_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="front_left_wheel"/>
    <origin xyz="0.256 0.285 0.033" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="front_left_wheel">
    <inertial><mass value="2.6"/><inertia ixx="0.025" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.025"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.165" length="0.115"/></geometry></collision>
  </link>
  <joint name="front_right_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="front_right_wheel"/>
    <origin xyz="0.256 -0.285 0.033" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="front_right_wheel">
    <inertial><mass value="2.6"/><inertia ixx="0.025" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.025"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.165" length="0.115"/></geometry></collision>
  </link>
  <joint name="rear_left_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="rear_left_wheel"/>
    <origin xyz="-0.256 0.285 0.033" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="rear_left_wheel">
    <inertial><mass value="2.6"/><inertia ixx="0.025" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.025"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.165" length="0.115"/></geometry></collision>
  </link>
  <joint name="rear_right_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="rear_right_wheel"/>
    <origin xyz="-0.256 -0.285 0.033" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="rear_right_wheel">
    <inertial><mass value="2.6"/><inertia ixx="0.025" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.025"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.165" length="0.115"/></geometry></collision>
  </link>
</robot>
