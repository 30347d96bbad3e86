<robot name="detached">
 rpyink name="a"/>
  <link name="b"/>
  <link name="c"/>
  <joint name="b_to_c" type="continuous"><parent link="b"/><child link="c"/></joint>
  <joint name="c_to_b" type="continuous"><parent link="c"/><child link="b"/></joint>
</robot>
