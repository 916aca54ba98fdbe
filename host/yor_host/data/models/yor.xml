<!--
  YOR (bimanual mobile manipulator) for MuJoCo: the robot alone (base, lift, shoulder plate, both
  PiPERs, grippers, park rests, head-camera site), primitive geometry only, loads offline.
  No scene: the simulator's scenes (hil_sim.scene) attach this file to a room.
  Provenance and every modelling choice: README.md beside this file.
  PiPER frames, joint axes and inertials (bodies *_base_link .. *_link6): MuJoCo Menagerie
  agilex_piper/piper.xml (MIT License, Google DeepMind; derived from AgileX's piper_description
  URDF), with its meshes removed. Joint ranges: the tighter of piper-sdk's
  and that model's (yor_host.config.ceilings). Everything else is the project's own.
  Frames: world and base z up, x forward, y left (REP-103). Units: m, kg, rad, N, N*m.
-->
<mujoco model="yor">
  <compiler angle="radian" autolimits="true"/>
  <!-- the options of the simulated world (sim/hil_sim/models/room.xml), equal: elliptic friction
       cones with impratio 10 hold a grasped object (the host computes no contacts) -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.005 0.0001"/>
    <default class="piper">
      <joint type="hinge" axis="0 0 1" frictionloss="0.3" armature="0.005"/>
    </default>
    <default class="gripper">
      <joint type="hinge" axis="0 1 0" range="0 1.0" damping="0.05" armature="0.001" frictionloss="0.01"/>
    </default>
    <default class="arm_col">
      <geom type="capsule" rgba="0.75 0.75 0.78 1"/>
    </default>
    <default class="pad_col">
      <geom type="box" condim="4" friction="1.2 0.02 0.001" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="body_col">
      <geom type="box" rgba="0.25 0.27 0.3 1"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <worldbody>
    <!-- swerve base: origin on the floor under the footprint centre; planar joints x, y, yaw -->
    <body name="base" pos="0 0 0">
      <joint name="base_x" type="slide" axis="1 0 0" damping="50"/>
      <joint name="base_y" type="slide" axis="0 1 0" damping="50"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" damping="5"/>
      <inertial pos="0 0 0.14" mass="22.0" diaginertia="0.6 0.45 0.9"/>
      <site name="base_origin" pos="0 0 0" size="0.01" group="4"/>
      <!-- chassis 0.345 (x) x 0.43 (y) m; swerve modules at (+-0.106, +-0.152) -->
      <geom name="chassis_col" class="body_col" pos="0 0 0.13" size="0.1725 0.215 0.07"/>
      <geom name="wheel_fl" class="body_col" type="cylinder" pos="0.106 0.152 0.051" quat="0.707107 0.707107 0 0" size="0.05 0.02"/>
      <geom name="wheel_fr" class="body_col" type="cylinder" pos="0.106 -0.152 0.051" quat="0.707107 0.707107 0 0" size="0.05 0.02"/>
      <geom name="wheel_rr" class="body_col" type="cylinder" pos="-0.106 -0.152 0.051" quat="0.707107 0.707107 0 0" size="0.05 0.02"/>
      <geom name="wheel_rl" class="body_col" type="cylinder" pos="-0.106 0.152 0.051" quat="0.707107 0.707107 0 0" size="0.05 0.02"/>
      <!-- standing-desk lift, fixed stage -->
      <geom name="column_col" class="body_col" pos="0 0 0.39" size="0.05 0.07 0.19"/>

      <!-- moving stage: origin (site lift_top) = top centre of the shoulder plate, 0.60 m + travel
           above the floor -->
      <body name="lift" pos="0 0 0.60">
        <joint name="lift" type="slide" axis="0 0 1" range="0 0.64" damping="200"/>
        <inertial pos="0 0 -0.12" mass="4.0" diaginertia="0.06 0.06 0.01"/>
        <site name="lift_top" pos="0 0 0" size="0.01" rgba="0 0.6 1 1"/>
        <!-- ZED 2i head camera (left eye), mount [estimate]: 0.15 m above and 0.05 m ahead of
             lift_top, pitched 20 deg down. Site axes = ROS optical frame: z along the optical
             axis, x right, y down (hil_sim.depth_camera) -->
        <site name="head_camera" pos="0.05 0 0.15" xyaxes="0 -1 0 -0.3420201433256687 0 -0.9396926207859084" size="0.015" group="4"/>
        <geom name="column_inner_col" class="body_col" pos="0 0 -0.152" size="0.04 0.06 0.15"/>
        <geom name="column_inner_vis" class="visual" type="box" pos="0 0 -0.32" size="0.04 0.06 0.32" rgba="0.35 0.37 0.4 1"/>
        <!-- shoulder plate: flat centre 0.12 m wide, two 0.10 m wings bent 45 deg down-outward -->
        <geom name="plate_center_col" class="body_col" pos="0 0 -0.002" size="0.06 0.06 0.002"/>
        <geom name="plate_left_col" class="body_col" pos="0 0.0939411254969543 -0.03676955262170047" quat="0.9238795325112867 -0.3826834323650898 0 0" size="0.06 0.05 0.002"/>
        <geom name="plate_right_col" class="body_col" pos="0 -0.0939411254969543 -0.03676955262170047" quat="0.9238795325112867 0.3826834323650898 0 0" size="0.06 0.05 0.002"/>
        <!-- park rests, one per arm (a part the builder mounts; host/yor_host/safety/park.py parks the
             arm on it before any disable). Dimensions in the arm's base frame (the frame of
             *_base_link: origin on the wing where the PiPER is bolted, z_b normal to the wing, x_b
             forward, y_b down the wing, outward), in mm, as [x_b] x [y_b] x [z_b] ranges; the right
             rest is the mirror image (y_b negated). Three pads, their tops parallel to the wing (the
             arm's J2, J3 and J5 axes lie along the wing, so the folded arm settles along -z_b):
               elbow pad  [-85, 30] x [225, 285] x [115.6, 135.6]   under the upper arm at the elbow
               palm pad   [-85, 25] x [-102, -50] x [156.3, 176.3]  under the gripper's palm
               jaw pad    [-85, 20] x [-195, -150] x [197.1, 217.1] under the closed jaws' tips
             joined behind the arm (x_b -101..-85) by a 30 x 16 mm spine at z_b 30..60 with a riser
             under each pad, and a foot [-101, -47] x [-40, 40] x [0, 30] bolted to the wing's rear
             edge. The pads touch the arm (0.5 mm gap) in the park pose J = (-90, 5.73, -5.73, 0, 0, 0)
             deg (left; right J1 = +90), closed jaws; 20 mm stock, e.g. a printed part (PETG) with a
             rubber face, ~0.25 kg each [estimate]. -->
        <body name="left_park_rest">
          <inertial pos="-0.05 0.22 0.0" mass="0.25" diaginertia="0.003 0.003 0.001"/>
          <geom name="left_rest_elbow_pad_col" class="body_col" type="box" pos="-0.0275 0.3645 -0.1269" quat="0.9238795 -0.3826834 0.0000000 0.0000000" size="0.0575 0.0300 0.0100" rgba="0.85 0.55 0.2 1"/>
          <geom name="left_rest_palm_pad_col" class="body_col" type="box" pos="-0.0300 0.1592 0.1359" quat="0.9238795 -0.3826834 0.0000000 0.0000000" size="0.0550 0.0260 0.0100" rgba="0.85 0.55 0.2 1"/>
          <geom name="left_rest_jaw_pad_col" class="body_col" type="box" pos="-0.0325 0.1198 0.2331" quat="0.9238795 -0.3826834 0.0000000 0.0000000" size="0.0525 0.0225 0.0100" rgba="0.85 0.55 0.2 1"/>
          <geom name="left_rest_spine_col" class="body_col" type="box" pos="-0.0930 0.1590 -0.0354" quat="0.9238795 -0.3826834 0.0000000 0.0000000" size="0.0080 0.2400 0.0150" rgba="0.85 0.55 0.2 1"/>
          <geom name="left_rest_palm_riser_col" class="body_col" type="box" pos="-0.0930 0.1181 0.0948" quat="0.9238795 -0.3826834 0.0000000 0.0000000" size="0.0080 0.0260 0.0481" rgba="0.85 0.55 0.2 1"/>
          <geom name="left_rest_jaw_riser_col" class="body_col" type="box" pos="-0.0930 0.0643 0.1775" quat="0.9238795 -0.3826834 0.0000000 0.0000000" size="0.0080 0.0225 0.0686" rgba="0.85 0.55 0.2 1"/>
          <geom name="left_rest_elbow_riser_col" class="body_col" type="box" pos="-0.0930 0.3378 -0.1536" quat="0.9238795 -0.3826834 0.0000000 0.0000000" size="0.0080 0.0300 0.0278" rgba="0.85 0.55 0.2 1"/>
          <geom name="left_rest_foot_col" class="body_col" type="box" pos="-0.0740 0.1060 -0.0247" quat="0.9238795 -0.3826834 0.0000000 0.0000000" size="0.0270 0.0400 0.0150" rgba="0.85 0.55 0.2 1"/>
        </body>
        <body name="right_park_rest">
          <inertial pos="-0.05 -0.22 0.0" mass="0.25" diaginertia="0.003 0.003 0.001"/>
          <geom name="right_rest_elbow_pad_col" class="body_col" type="box" pos="-0.0275 -0.3645 -0.1269" quat="0.9238795 0.3826834 0.0000000 0.0000000" size="0.0575 0.0300 0.0100" rgba="0.85 0.55 0.2 1"/>
          <geom name="right_rest_palm_pad_col" class="body_col" type="box" pos="-0.0300 -0.1592 0.1359" quat="0.9238795 0.3826834 0.0000000 0.0000000" size="0.0550 0.0260 0.0100" rgba="0.85 0.55 0.2 1"/>
          <geom name="right_rest_jaw_pad_col" class="body_col" type="box" pos="-0.0325 -0.1198 0.2331" quat="0.9238795 0.3826834 0.0000000 0.0000000" size="0.0525 0.0225 0.0100" rgba="0.85 0.55 0.2 1"/>
          <geom name="right_rest_spine_col" class="body_col" type="box" pos="-0.0930 -0.1590 -0.0354" quat="0.9238795 0.3826834 0.0000000 0.0000000" size="0.0080 0.2400 0.0150" rgba="0.85 0.55 0.2 1"/>
          <geom name="right_rest_palm_riser_col" class="body_col" type="box" pos="-0.0930 -0.1181 0.0948" quat="0.9238795 0.3826834 0.0000000 0.0000000" size="0.0080 0.0260 0.0481" rgba="0.85 0.55 0.2 1"/>
          <geom name="right_rest_jaw_riser_col" class="body_col" type="box" pos="-0.0930 -0.0643 0.1775" quat="0.9238795 0.3826834 0.0000000 0.0000000" size="0.0080 0.0225 0.0686" rgba="0.85 0.55 0.2 1"/>
          <geom name="right_rest_elbow_riser_col" class="body_col" type="box" pos="-0.0930 -0.3378 -0.1536" quat="0.9238795 0.3826834 0.0000000 0.0000000" size="0.0080 0.0300 0.0278" rgba="0.85 0.55 0.2 1"/>
          <geom name="right_rest_foot_col" class="body_col" type="box" pos="-0.0740 -0.1060 -0.0247" quat="0.9238795 0.3826834 0.0000000 0.0000000" size="0.0270 0.0400 0.0150" rgba="0.85 0.55 0.2 1"/>
        </body>

      <!-- left PiPER: base on the left wing of the shoulder plate, z-axis leaning 45 deg outward -->
      <body name="left_base_link" childclass="piper" pos="0 0.09535533905932739 -0.035355339059327376" quat="0.9238795325112867 -0.3826834323650898 0 0">
        <inertial pos="-0.00979275 1.82906e-06 0.04101" quat="0.692988 -0.137524 -0.137826 0.69416" mass="0.162549"
          diaginertia="0.000269445 0.000227478 0.000221437"/>
        <geom name="left_base_link_col" class="arm_col" fromto="0 0 0.045 0 0 0.075"  size="0.045"/>
        <body name="left_link1" pos="0 0 0.123" quat="0.707105 0 0 -0.707108">
          <inertial pos="0.00131676 0.000310289 -0.00922875" quat="0.557105 0.432155 0.377373 0.600388" mass="0.097868"
            diaginertia="9.25942e-05 8.3083e-05 7.69469e-05"/>
          <joint name="left_joint1" range="-2.6179938779914944 2.6179938779914944"/>
          <geom name="left_link1_col" class="arm_col" fromto="-0.04 0 0 0.04 0 0" size="0.036"/>
          <body name="left_link2" quat="0.499998 0.5 -0.500002 -0.5">
            <inertial pos="0.148794 -0.00242027 0.00175155" quat="-0.0249063 0.70684 0.00803509 0.706889" mass="0.290889"
              diaginertia="0.00177549 0.00173142 0.00014552"/>
            <joint name="left_joint2" range="0.0 3.14"/>
            <geom name="left_link2_col" class="arm_col" fromto="0.05 0.005 0 0.28358 0.028726 0" size="0.032"/>
            <body name="left_link3" pos="0.28358 0.028726 0" quat="0.998726 0 0 0.0504536">
              <inertial pos="-0.0996835 0.0349477 0.000508026" quat="0.0777021 0.702287 -0.0990541 0.700674"
                mass="0.290848" diaginertia="0.000241946 0.000222224 0.000100384"/>
              <joint name="left_joint3" range="-2.697 0.0"/>
              <geom name="left_link3_col" class="arm_col" fromto="0 0 0 -0.2 0.0566 0" size="0.028"/>
              <body name="left_link4" pos="-0.24221 0.068514 0" quat="0.544767 -0.544769 -0.450809 0.450808">
                <inertial pos="0.000276465 -0.00102804 -0.00472831" quat="0.492305 0.505285 0.503294 0.499017"
                  mass="0.127087" diaginertia="4.87057e-05 4.10595e-05 3.82001e-05"/>
                <joint name="left_joint4" range="-1.7453292519943295 1.7453292519943295"/>
                <geom name="left_link4_col" class="arm_col" fromto="0 0 -0.035 0 0 0" size="0.026"/>
                <body name="left_link5" quat="0.707105 0.707108 0 0">
                  <inertial pos="8.82262e-05 0.0566829 -0.0019612" quat="0.507447 0.490986 0.506887 0.494466"
                    mass="0.144711" diaginertia="0.001 0.001 0.001"/>
                  <joint name="left_joint5" range="-1.22 1.22"/>
                  <geom name="left_link5_col" class="arm_col" fromto="0 0.03 0 0 0.07 0" size="0.026"/>
                  <body name="left_link6" pos="0 0.091 0.0014165" quat="0 0 -0.707105 -0.707108">
                    <!-- 1.2 kg as in the reference: link6 with the stock gripper housing; stands in for
                         YOR's custom gripper body, Dynamixel and iPhone [estimate] -->
                    <inertial pos="0.0010312 0.0121761 0.0315481" quat="0.0230402 0.707091 0.0373344 0.70576" mass="1.2"
                      diaginertia="0.001 0.001 0.001"/>
                    <joint name="left_joint6" range="-2.0943951023931953 2.0943951023931953"/>
                    <site name="left_flange" pos="0 0 0" size="0.005" group="4"/>
                    <!-- custom gripper: palm, fixed jaw, wrist iPhone (Dynamixel inside the palm) -->
                    <geom name="left_palm_col" class="arm_col" type="box" pos="0.01 0 0.018" size="0.045 0.03 0.018"/>
                    <geom name="left_fixed_jaw_col" class="pad_col" type="box" pos="-0.012 0 0.085" size="0.006 0.02 0.05"/>
                    <geom name="left_phone_col" class="arm_col" type="box" pos="-0.045 0 0.06" size="0.004 0.036 0.073"/>
                    <site name="left_ee" pos="0 0 0.12" size="0.006" rgba="1 0 0 1"/>
                    <body name="left_gripper_jaw" pos="0.034 0 0.036" quat="0.985882 0 -0.167443 0">
                      <inertial pos="0 0 0.05" mass="0.03" diaginertia="3e-5 3e-5 4e-6"/>
                      <joint name="left_gripper" class="gripper"/>
                      <geom name="left_moving_jaw_col" class="pad_col" type="box" pos="0 0 0.052" size="0.006 0.02 0.052"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- right PiPER: base on the right wing of the shoulder plate, z-axis leaning 45 deg outward -->
      <body name="right_base_link" childclass="piper" pos="0 -0.09535533905932739 -0.035355339059327376" quat="0.9238795325112867 0.3826834323650898 0 0">
        <inertial pos="-0.00979275 1.82906e-06 0.04101" quat="0.692988 -0.137524 -0.137826 0.69416" mass="0.162549"
          diaginertia="0.000269445 0.000227478 0.000221437"/>
        <geom name="right_base_link_col" class="arm_col" fromto="0 0 0.045 0 0 0.075"  size="0.045"/>
        <body name="right_link1" pos="0 0 0.123" quat="0.707105 0 0 -0.707108">
          <inertial pos="0.00131676 0.000310289 -0.00922875" quat="0.557105 0.432155 0.377373 0.600388" mass="0.097868"
            diaginertia="9.25942e-05 8.3083e-05 7.69469e-05"/>
          <joint name="right_joint1" range="-2.6179938779914944 2.6179938779914944"/>
          <geom name="right_link1_col" class="arm_col" fromto="-0.04 0 0 0.04 0 0" size="0.036"/>
          <body name="right_link2" quat="0.499998 0.5 -0.500002 -0.5">
            <inertial pos="0.148794 -0.00242027 0.00175155" quat="-0.0249063 0.70684 0.00803509 0.706889" mass="0.290889"
              diaginertia="0.00177549 0.00173142 0.00014552"/>
            <joint name="right_joint2" range="0.0 3.14"/>
            <geom name="right_link2_col" class="arm_col" fromto="0.05 0.005 0 0.28358 0.028726 0" size="0.032"/>
            <body name="right_link3" pos="0.28358 0.028726 0" quat="0.998726 0 0 0.0504536">
              <inertial pos="-0.0996835 0.0349477 0.000508026" quat="0.0777021 0.702287 -0.0990541 0.700674"
                mass="0.290848" diaginertia="0.000241946 0.000222224 0.000100384"/>
              <joint name="right_joint3" range="-2.697 0.0"/>
              <geom name="right_link3_col" class="arm_col" fromto="0 0 0 -0.2 0.0566 0" size="0.028"/>
              <body name="right_link4" pos="-0.24221 0.068514 0" quat="0.544767 -0.544769 -0.450809 0.450808">
                <inertial pos="0.000276465 -0.00102804 -0.00472831" quat="0.492305 0.505285 0.503294 0.499017"
                  mass="0.127087" diaginertia="4.87057e-05 4.10595e-05 3.82001e-05"/>
                <joint name="right_joint4" range="-1.7453292519943295 1.7453292519943295"/>
                <geom name="right_link4_col" class="arm_col" fromto="0 0 -0.035 0 0 0" size="0.026"/>
                <body name="right_link5" quat="0.707105 0.707108 0 0">
                  <inertial pos="8.82262e-05 0.0566829 -0.0019612" quat="0.507447 0.490986 0.506887 0.494466"
                    mass="0.144711" diaginertia="0.001 0.001 0.001"/>
                  <joint name="right_joint5" range="-1.22 1.22"/>
                  <geom name="right_link5_col" class="arm_col" fromto="0 0.03 0 0 0.07 0" size="0.026"/>
                  <body name="right_link6" pos="0 0.091 0.0014165" quat="0 0 -0.707105 -0.707108">
                    <!-- 1.2 kg as in the reference: link6 with the stock gripper housing; stands in for
                         YOR's custom gripper body, Dynamixel and iPhone [estimate] -->
                    <inertial pos="0.0010312 0.0121761 0.0315481" quat="0.0230402 0.707091 0.0373344 0.70576" mass="1.2"
                      diaginertia="0.001 0.001 0.001"/>
                    <joint name="right_joint6" range="-2.0943951023931953 2.0943951023931953"/>
                    <site name="right_flange" pos="0 0 0" size="0.005" group="4"/>
                    <!-- custom gripper: palm, fixed jaw, wrist iPhone (Dynamixel inside the palm) -->
                    <geom name="right_palm_col" class="arm_col" type="box" pos="0.01 0 0.018" size="0.045 0.03 0.018"/>
                    <geom name="right_fixed_jaw_col" class="pad_col" type="box" pos="-0.012 0 0.085" size="0.006 0.02 0.05"/>
                    <geom name="right_phone_col" class="arm_col" type="box" pos="-0.045 0 0.06" size="0.004 0.036 0.073"/>
                    <site name="right_ee" pos="0 0 0.12" size="0.006" rgba="1 0 0 1"/>
                    <body name="right_gripper_jaw" pos="0.034 0 0.036" quat="0.985882 0 -0.167443 0">
                      <inertial pos="0 0 0.05" mass="0.03" diaginertia="3e-5 3e-5 4e-6"/>
                      <joint name="right_gripper" class="gripper"/>
                      <geom name="right_moving_jaw_col" class="pad_col" type="box" pos="0 0 0.052" size="0.006 0.02 0.052"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- links that are not parent and child but whose housings always touch (the joint between
         them sits inside both); parent-child pairs are excluded by MuJoCo already -->
    <exclude body1="left_base_link" body2="left_link2"/>
    <exclude body1="left_link1" body2="left_link3"/>
    <exclude body1="left_link2" body2="left_link4"/>
    <exclude body1="left_link3" body2="left_link5"/>
    <exclude body1="left_link4" body2="left_link6"/>
    <exclude body1="left_link5" body2="left_gripper_jaw"/>
    <exclude body1="right_base_link" body2="right_link2"/>
    <exclude body1="right_link1" body2="right_link3"/>
    <exclude body1="right_link2" body2="right_link4"/>
    <exclude body1="right_link3" body2="right_link5"/>
    <exclude body1="right_link4" body2="right_link6"/>
    <exclude body1="right_link5" body2="right_gripper_jaw"/>
  </contact>

  <actuator>
    <!-- base and lift follow their own plants (hil_sim.swerve_plant, the lift firmware's plant):
         the simulator writes their positions as ctrl; stiff servos stand for the real drives -->
    <position name="base_x" joint="base_x" kp="20000" kv="1400"/>
    <position name="base_y" joint="base_y" kp="20000" kv="1400"/>
    <position name="base_yaw" joint="base_yaw" kp="500" kv="50"/>
    <position name="lift" joint="lift" kp="20000" kv="900" ctrlrange="0 0.64" forcerange="-800 800"/>
    <!-- arms: joint torque in N*m (the emulated PiPER writes its MIT law here), clamped to the
         motors' peak torque [estimate]; grippers: Dynamixel output torque -->
    <motor name="left_joint1" joint="left_joint1" ctrlrange="-20.0 20.0"/>
    <motor name="left_joint2" joint="left_joint2" ctrlrange="-20.0 20.0"/>
    <motor name="left_joint3" joint="left_joint3" ctrlrange="-20.0 20.0"/>
    <motor name="left_joint4" joint="left_joint4" ctrlrange="-5.0 5.0"/>
    <motor name="left_joint5" joint="left_joint5" ctrlrange="-5.0 5.0"/>
    <motor name="left_joint6" joint="left_joint6" ctrlrange="-5.0 5.0"/>
    <motor name="left_gripper" joint="left_gripper" ctrlrange="-4.1 4.1"/>
    <motor name="right_joint1" joint="right_joint1" ctrlrange="-20.0 20.0"/>
    <motor name="right_joint2" joint="right_joint2" ctrlrange="-20.0 20.0"/>
    <motor name="right_joint3" joint="right_joint3" ctrlrange="-20.0 20.0"/>
    <motor name="right_joint4" joint="right_joint4" ctrlrange="-5.0 5.0"/>
    <motor name="right_joint5" joint="right_joint5" ctrlrange="-5.0 5.0"/>
    <motor name="right_joint6" joint="right_joint6" ctrlrange="-5.0 5.0"/>
    <motor name="right_gripper" joint="right_gripper" ctrlrange="-4.1 4.1"/>
  </actuator>

  <keyframe>
    <!-- lift at 0.30 m, arms in the reference model's home pose (upper arm up, forearm forward),
         jaws closed; a scene's objects start where its MJCF places them -->
    <key name="home" qpos="0 0 0 0.3 0 1.57 -1.3485 0 0 0 0 0 1.57 -1.3485 0 0 0 0" ctrl="0 0 0 0.3 0 0 0 0 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>

