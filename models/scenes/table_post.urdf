<?xml version="1.0"?>
<!-- A table and a vertical post in front of an arm whose base is at the world
     origin: the post (a cylinder, 4 cm in radius, 0.6 m high) stands on the table
     between the arm's two sides, so that swinging from one side to the other
     (models.scene_files.POST_START_Q / POST_GOAL_Q) must go round it.  Every link
     is welded to the root link "world".  Units: m, rad. -->
<robot name="table_post">
  <link name="world"/>
  <link name="table">
    <collision name="table_top">
      <origin xyz="0.45 0 -0.02"/>
      <geometry><box size="1.3 1.2 0.04"/></geometry>
    </collision>
  </link>
  <joint name="world_table" type="fixed">
    <parent link="world"/><child link="table"/>
  </joint>
  <link name="post">
    <collision name="post">
      <origin xyz="0 0 0.3"/>
      <geometry><cylinder radius="0.04" length="0.6"/></geometry>
    </collision>
  </link>
  <joint name="table_post" type="fixed">
    <parent link="table"/><child link="post"/>
    <origin xyz="0.5 0 0"/>
  </joint>
</robot>
