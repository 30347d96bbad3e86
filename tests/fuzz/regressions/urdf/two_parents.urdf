<robot name="diamond">
  <link name="a"/>
  <link name="b"/>
  <link name="c"/>
  <link name="d"/>
  <joint name="a_b" type="continuous"><parent link="a"/><child link="b"/></joint>
  <joint name="a_c" type="continuous"><parent link="a"/><child link="c"/></joint>
  <joint name="b_d" type="continuous"><parent link="b"/><child link="d"/></joint>
  <joint name="c_d" type="continuous"><parent link="c"/><child link="d"/></joint>
</robot>
