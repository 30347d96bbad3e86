<?xml version="1.0"?>
<robot name="two">
  <link name="base"/>
  <link name="a"/>
  <link name="b"/>
  <link name="tip"/>
  <joint name="j1" type="revolute">
    <parent link="base"/>
    <child link="a"/>
    <origin xyz="0 0 0.5" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="a"/>
    <child link="b"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.5" effort="1" velocity="0.2"/>
  </joint>
  <joint name="flange" type="fixed">
    <parent link="b"/>
    <child link="tip"/>
    <origin xyz="0 0 0.1" rpy="0.1 0.2 0.3"/>
  </joint>
</robot>
