<robot name="cycle">
  <link name="a"/>
  <link name="b"/>
  <link name="c"/>
  <joint name="c_to_b" type="continuous"><parent link="c"/><child link="b"/></joint>
  <joint name="a_to_b" type="continuous"><parent link="a"/><child link="b"/></joint>
  <joint name="b_to_c" type="continuous"><parent link="b"/><child link="c"/></joint>
</robot>
