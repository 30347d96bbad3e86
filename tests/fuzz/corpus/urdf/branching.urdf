<robot name="tree">
  <link name="root"/>
  <link name="left"/>
  <link name="right"/>
  <joint name="l" type="continuous">
    <parent link="root"/>
    <child link="left"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="r" type="revolute">
    <parent link="root"/>
    <child link="right"/>
    <origin xyz="1 2 3"/>
    <limit lower="-3" upper="3" effort="1" velocity="0"/>
  </joint>
</robot>
