<!--
  The room of YOR's simulator: floor, four walls (6 m x 6 m, 1.5 m high), a light and a table.
  The project's own (MIT, this repository). No robot and no loose objects: hil_sim.scene attaches
  the robot's MJCF (yor_host/data/models/yor.xml) and the objects (box.xml) to this file.
  The physics options are the world's: they stay in effect for everything attached. Elliptic
  friction cones with impratio 10 (MuJoCo's advice for grasping): with the default pyramidal
  cones and impratio 1 a box pinched by both grippers creeps out of the jaws under its own
  weight (45 mm in 20 s, back on the table after ~5 s; elliptic: 1.9 mm; tests/sim/test_grip_demo.py).
  Frames: world z up, x forward (the robot's home heading), y left. Units: m, kg, rad.
-->
<mujoco model="yor">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <default>
    <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.005 0.0001"/>
    <default class="scene">
      <geom type="box" rgba="0.8 0.8 0.75 1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512" rgb1="0.32 0.34 0.36" rgb2="0.42 0.44 0.46"/>
    <material name="grid" texture="grid" texrepeat="6 6" reflectance="0.1"/>
    <material name="wood" rgba="0.62 0.48 0.33 1"/>
  </asset>

  <worldbody>
    <light name="top" pos="0 0 3.0" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.05" material="grid"/>
    <!-- room: 6 m x 6 m, walls 1.5 m high -->
    <geom name="wall_front" class="scene" pos="3.05 0 0.75" size="0.05 3.1 0.75"/>
    <geom name="wall_back" class="scene" pos="-3.05 0 0.75" size="0.05 3.1 0.75"/>
    <geom name="wall_left" class="scene" pos="0 3.05 0.75" size="3.0 0.05 0.75"/>
    <geom name="wall_right" class="scene" pos="0 -3.05 0.75" size="3.0 0.05 0.75"/>
    <!-- table: top 0.6 x 1.2 m at 0.72 m, its near edge 0.30 m ahead of the base centre -->
    <body name="table" pos="0.60 0 0">
      <geom name="table_top" class="scene" material="wood" pos="0 0 0.70" size="0.30 0.60 0.02"/>
      <geom name="table_leg_fl" class="scene" material="wood" pos="0.26 0.56 0.34" size="0.025 0.025 0.34"/>
      <geom name="table_leg_fr" class="scene" material="wood" pos="0.26 -0.56 0.34" size="0.025 0.025 0.34"/>
      <geom name="table_leg_rl" class="scene" material="wood" pos="-0.26 0.56 0.34" size="0.025 0.025 0.34"/>
      <geom name="table_leg_rr" class="scene" material="wood" pos="-0.26 -0.56 0.34" size="0.025 0.025 0.34"/>
    </body>
  </worldbody>
</mujoco>
