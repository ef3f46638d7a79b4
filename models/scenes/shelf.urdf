<?xml version="1.0"?>
<!-- A table and a three-compartment shelf in front of an arm whose base is at the
     world origin (armstack's Panda shelf task: models.scene_files.SHELF_START_Q /
     SHELF_GOAL_Q).  Every link is welded to the root link "world"; boards are 2 cm
     thick; the table top is the plane z = 0.  Units: m, rad. -->
<robot name="shelf">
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
  <!-- The shelf's frame: the middle of its front edge, on the table top.  It is
       0.3 m deep (x 0.5 .. 0.8), 0.64 m wide (y -0.32 .. 0.32) and 0.9 m high. -->
  <link name="shelf">
    <collision name="shelf_bottom">
      <origin xyz="0.15 0 0.01"/>
      <geometry><box size="0.3 0.6 0.02"/></geometry>
    </collision>
    <collision name="shelf_board_low">
      <origin xyz="0.15 0 0.30"/>
      <geometry><box size="0.3 0.6 0.02"/></geometry>
    </collision>
    <collision name="shelf_board_high">
      <origin xyz="0.15 0 0.60"/>
      <geometry><box size="0.3 0.6 0.02"/></geometry>
    </collision>
    <collision name="shelf_top">
      <origin xyz="0.15 0 0.89"/>
      <geometry><box size="0.3 0.6 0.02"/></geometry>
    </collision>
    <collision name="shelf_side_left">
      <origin xyz="0.15 0.31 0.45"/>
      <geometry><box size="0.3 0.02 0.9"/></geometry>
    </collision>
    <collision name="shelf_side_right">
      <origin xyz="0.15 -0.31 0.45"/>
      <geometry><box size="0.3 0.02 0.9"/></geometry>
    </collision>
    <collision name="shelf_back">
      <origin xyz="0.31 0 0.45"/>
      <geometry><box size="0.02 0.64 0.9"/></geometry>
    </collision>
  </link>
  <joint name="table_shelf" type="fixed">
    <parent link="table"/><child link="shelf"/>
    <origin xyz="0.5 0 0"/>
  </joint>
</robot>
