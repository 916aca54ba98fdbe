<!--
  A loose object of YOR's simulator: an open-top cardboard box on the table of room.xml, for a
  bimanual grip. The project's own (MIT, this repository). hil_sim.scene attaches it to the room
  after the robot (so the robot's joints come first in qpos and the box's freejoint last).
  Units: m, kg.
-->
<mujoco model="box">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <!-- conaffinity 1 | 2: the recycling bin (hil_sim.recycle_scene, contact group 2) touches the box
         and nothing of the robot -->
    <geom contype="1" conaffinity="3" condim="3" friction="0.8 0.005 0.0001"/>
    <default class="scene">
      <geom type="box" rgba="0.8 0.8 0.75 1"/>
    </default>
  </default>

  <asset>
    <material name="cardboard" rgba="0.72 0.56 0.36 1"/>
  </asset>

  <worldbody>
    <!-- open-top cardboard box: 0.26 (x) x 0.36 (y) x 0.18 (z) m outside, 8 mm walls, 0.4 kg;
         each gripper pinches the top edge of one side wall (y = +-0.176) -->
    <body name="box" pos="0.45 0 0.81">
      <freejoint name="box"/>
      <inertial pos="0 0 -0.02" mass="0.4" diaginertia="0.0062 0.0038 0.0066"/>
      <geom name="box_bottom" class="scene" material="cardboard" pos="0 0 -0.086" size="0.13 0.18 0.004"/>
      <geom name="box_wall_left" class="scene" material="cardboard" pos="0 0.176 0.004" size="0.13 0.004 0.086"/>
      <geom name="box_wall_right" class="scene" material="cardboard" pos="0 -0.176 0.004" size="0.13 0.004 0.086"/>
      <geom name="box_wall_front" class="scene" material="cardboard" pos="0.126 0 0.004" size="0.004 0.172 0.086"/>
      <geom name="box_wall_back" class="scene" material="cardboard" pos="-0.126 0 0.004" size="0.004 0.172 0.086"/>
    </body>
  </worldbody>
</mujoco>
