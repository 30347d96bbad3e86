<robot name="far">
  <link name="base"/>
  <link name="a"/>
  <link name="b"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="a"/><origin xyz="1e308 0 0"/></joint>
  <joint name="j2" type="continuous"><parent link="a"/><child link="b"/><origin xyz="1e308 0 0"/></joint>
</robot>
