<!--
  BHR10 stand-in: 1.60 m, 62.0 kg, 26 position-controlled joints (6 per leg, 7 per arm).
  The ONE source of kinematics and dynamics: PlaCo loads it with placo.Flags.mjcf, MuJoCo with
  mujoco.MjSpec (locoman/robot/models.py adds the free joint, floor, servos, sensors, camera and
  the palm pads there). Conventions: +x forward, +y left, +z up; all joint angles are zero with
  straight legs and arms hanging; sole at z = 0.
  Sites are frames for PlaCo (pinocchio drops sites of the root body, so none is put there, and reads site
  orientations only as quat).
  Segment masses (kg): trunk 8, chest 14, head 4; per leg 13.5 (hip 1.2 + 1.5, thigh 6, shank 3,
  ankle 0.5, foot 1.1, sole plate 0.2); per arm 4.5 (shoulder 0.6 + 0.6, upper arm 1.4,
  forearm 0.9, wrist 0.3 + 0.2, hand 0.5).
-->
<mujoco model="bhr10">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="bhr10">
      <geom contype="2" conaffinity="1" condim="3" friction="1.0 0.02 0.001" rgba="0.72 0.74 0.78 1"/>
      <default class="leg">
        <joint damping="0.2" armature="0.05"/>
      </default>
      <default class="arm">
        <joint damping="0.1" armature="0.02"/>
      </default>
      <default class="sole">
        <geom rgba="0.15 0.15 0.17 1"/>
      </default>
      <default class="palm">
        <geom rgba="0.25 0.25 0.28 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.84" childclass="bhr10">
      <!-- pelvis -->
      <inertial pos="0 0 0" mass="8" diaginertia="0.075 0.0417 0.0867"/>
      <geom name="pelvis" type="box" size="0.09 0.14 0.07"/>

      <body name="chest" pos="0 0 0.10">
        <inertial pos="0 0 0.20" mass="14" diaginertia="0.3215 0.243 0.191"/>
        <geom name="chest" type="box" pos="0 0 0.20" size="0.11 0.16 0.19"/>
        <site name="imu" pos="0 0 0.10"/>

        <!-- left arm -->
        <body name="left_shoulder_pitch_link" pos="0 0.20 0.36">
          <joint name="left_shoulder_pitch" class="arm" axis="0 1 0" range="-3.0 1.0"/>
          <inertial pos="0 0.02 0" mass="0.6" diaginertia="0.0008 0.0008 0.0008"/>
          <geom type="sphere" size="0.05"/>
          <body name="left_shoulder_roll_link">
            <joint name="left_shoulder_roll" class="arm" axis="1 0 0" range="-0.3 2.6"/>
            <inertial pos="0 0 -0.03" mass="0.6" diaginertia="0.0008 0.0008 0.0008"/>
            <body name="left_upper_arm">
              <joint name="left_shoulder_yaw" class="arm" axis="0 0 1" range="-1.6 1.6"/>
              <inertial pos="0 0 -0.13" mass="1.4" diaginertia="0.00985 0.00985 0.0014"/>
              <geom type="capsule" fromto="0 0 -0.04 0 0 -0.24" size="0.045"/>
              <body name="left_forearm" pos="0 0 -0.28">
                <joint name="left_elbow" class="arm" axis="0 1 0" range="-2.5 0.1"/>
                <inertial pos="0 0 -0.11" mass="0.9" diaginertia="0.00505 0.00505 0.00072"/>
                <geom type="capsule" fromto="0 0 -0.02 0 0 -0.19" size="0.04"/>
                <body name="left_wrist_yaw_link" pos="0 0 -0.20">
                  <joint name="left_wrist_yaw" class="arm" axis="0 0 1" range="-1.6 1.6"/>
                  <inertial pos="0 0 -0.025" mass="0.3" diaginertia="0.0002 0.0002 0.0002"/>
                  <body name="left_wrist_pitch_link" pos="0 0 -0.05">
                    <joint name="left_wrist_pitch" class="arm" axis="0 1 0" range="-1.2 1.2"/>
                    <inertial pos="0 0 0" mass="0.2" diaginertia="0.0001 0.0001 0.0001"/>
                    <body name="left_hand_link">
                      <joint name="left_wrist_roll" class="arm" axis="1 0 0" range="-1.2 1.2"/>
                      <inertial pos="0 0 -0.085" mass="0.5" diaginertia="0.00085 0.00123 0.00045"/>
                      <geom name="left_hand" class="palm" type="box" pos="0 0 -0.085" size="0.05 0.012 0.07"/>
                      <site name="left_hand" pos="0 0 -0.085"/>
                      <!-- palm surface, z = outward normal (towards -y: the left palm faces inwards) -->
                      <site name="left_palm" pos="0 -0.012 -0.085" quat="0.70710678 0.70710678 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>

        <!-- right arm (mirror of the left in y) -->
        <body name="right_shoulder_pitch_link" pos="0 -0.20 0.36">
          <joint name="right_shoulder_pitch" class="arm" axis="0 1 0" range="-3.0 1.0"/>
          <inertial pos="0 -0.02 0" mass="0.6" diaginertia="0.0008 0.0008 0.0008"/>
          <geom type="sphere" size="0.05"/>
          <body name="right_shoulder_roll_link">
            <joint name="right_shoulder_roll" class="arm" axis="1 0 0" range="-2.6 0.3"/>
            <inertial pos="0 0 -0.03" mass="0.6" diaginertia="0.0008 0.0008 0.0008"/>
            <body name="right_upper_arm">
              <joint name="right_shoulder_yaw" class="arm" axis="0 0 1" range="-1.6 1.6"/>
              <inertial pos="0 0 -0.13" mass="1.4" diaginertia="0.00985 0.00985 0.0014"/>
              <geom type="capsule" fromto="0 0 -0.04 0 0 -0.24" size="0.045"/>
              <body name="right_forearm" pos="0 0 -0.28">
                <joint name="right_elbow" class="arm" axis="0 1 0" range="-2.5 0.1"/>
                <inertial pos="0 0 -0.11" mass="0.9" diaginertia="0.00505 0.00505 0.00072"/>
                <geom type="capsule" fromto="0 0 -0.02 0 0 -0.19" size="0.04"/>
                <body name="right_wrist_yaw_link" pos="0 0 -0.20">
                  <joint name="right_wrist_yaw" class="arm" axis="0 0 1" range="-1.6 1.6"/>
                  <inertial pos="0 0 -0.025" mass="0.3" diaginertia="0.0002 0.0002 0.0002"/>
                  <body name="right_wrist_pitch_link" pos="0 0 -0.05">
                    <joint name="right_wrist_pitch" class="arm" axis="0 1 0" range="-1.2 1.2"/>
                    <inertial pos="0 0 0" mass="0.2" diaginertia="0.0001 0.0001 0.0001"/>
                    <body name="right_hand_link">
                      <joint name="right_wrist_roll" class="arm" axis="1 0 0" range="-1.2 1.2"/>
                      <inertial pos="0 0 -0.085" mass="0.5" diaginertia="0.00085 0.00123 0.00045"/>
                      <geom name="right_hand" class="palm" type="box" pos="0 0 -0.085" size="0.05 0.012 0.07"/>
                      <site name="right_hand" pos="0 0 -0.085"/>
                      <site name="right_palm" pos="0 0.012 -0.085" quat="0.70710678 -0.70710678 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- a child of the trunk, not of the chest: pinocchio misplaces sites of a fixed body nested
           in another fixed body -->
      <body name="head" pos="0 0 0.56">
        <inertial pos="0 0 0.10" mass="4" diaginertia="0.016 0.016 0.016"/>
        <geom name="neck" type="capsule" fromto="0 0 -0.06 0 0 0.02" size="0.04"/>
        <geom name="head" type="sphere" pos="0 0 0.10" size="0.10"/>
        <!-- depth camera: MuJoCo camera convention (looks along -z, y up), pitched 0.6 rad (34 deg)
             below the horizon; quat = xyaxes "0 -1 0 sin(0.6) 0 cos(0.6)" (pinocchio reads quat only) -->
        <site name="head_camera" pos="0.10 0 0.10" quat="0.66446302 0.24184476 -0.24184476 -0.66446302"/>
      </body>

      <!-- left leg -->
      <body name="left_hip_yaw_link" pos="0 0.09 0">
        <joint name="left_hip_yaw" class="leg" axis="0 0 1" range="-0.8 0.8"/>
        <inertial pos="0 0 -0.025" mass="1.2" diaginertia="0.003 0.003 0.003"/>
        <body name="left_hip_roll_link" pos="0 0 -0.05">
          <joint name="left_hip_roll" class="leg" axis="1 0 0" range="-0.4 0.6"/>
          <inertial pos="0 0 0" mass="1.5" diaginertia="0.004 0.004 0.004"/>
          <geom type="sphere" size="0.06"/>
          <body name="left_thigh">
            <joint name="left_hip_pitch" class="leg" axis="0 1 0" range="-1.9 0.6"/>
            <inertial pos="0 0 -0.15" mass="6" diaginertia="0.0722 0.0722 0.0147"/>
            <geom type="capsule" fromto="0 0 -0.05 0 0 -0.31" size="0.06"/>
            <body name="left_shank" pos="0 0 -0.36">
              <joint name="left_knee" class="leg" axis="0 1 0" range="0 2.4"/>
              <inertial pos="0 0 -0.16" mass="3" diaginertia="0.0343 0.0343 0.00375"/>
              <geom type="capsule" fromto="0 0 -0.03 0 0 -0.30" size="0.045"/>
              <body name="left_ankle_link" pos="0 0 -0.36">
                <joint name="left_ankle_pitch" class="leg" axis="0 1 0" range="-1.0 0.8"/>
                <inertial pos="0 0 0" mass="0.5" diaginertia="0.0005 0.0005 0.0005"/>
                <body name="left_foot_link">
                  <joint name="left_ankle_roll" class="leg" axis="1 0 0" range="-0.5 0.5"/>
                  <inertial pos="0.03 0 -0.025" mass="1.1" diaginertia="0.0015 0.0045 0.0055"/>
                  <geom type="box" pos="0.03 0 -0.025" size="0.06 0.045 0.02"/>
                  <!-- sole plate behind the six-axis force/torque sensor (a body of its own for MuJoCo) -->
                  <body name="left_sole" pos="0.04 0 -0.055">
                    <inertial pos="0 0 -0.0075" mass="0.2" diaginertia="0.0003 0.0008 0.0011"/>
                    <geom name="left_sole" class="sole" type="box" pos="0 0 -0.0075" size="0.11 0.06 0.0075"/>
                    <site name="left_foot_ft" pos="0 0 0"/>
                    <site name="left_foot" pos="0 0 -0.015"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- right leg (mirror of the left in y) -->
      <body name="right_hip_yaw_link" pos="0 -0.09 0">
        <joint name="right_hip_yaw" class="leg" axis="0 0 1" range="-0.8 0.8"/>
        <inertial pos="0 0 -0.025" mass="1.2" diaginertia="0.003 0.003 0.003"/>
        <body name="right_hip_roll_link" pos="0 0 -0.05">
          <joint name="right_hip_roll" class="leg" axis="1 0 0" range="-0.6 0.4"/>
          <inertial pos="0 0 0" mass="1.5" diaginertia="0.004 0.004 0.004"/>
          <geom type="sphere" size="0.06"/>
          <body name="right_thigh">
            <joint name="right_hip_pitch" class="leg" axis="0 1 0" range="-1.9 0.6"/>
            <inertial pos="0 0 -0.15" mass="6" diaginertia="0.0722 0.0722 0.0147"/>
            <geom type="capsule" fromto="0 0 -0.05 0 0 -0.31" size="0.06"/>
            <body name="right_shank" pos="0 0 -0.36">
              <joint name="right_knee" class="leg" axis="0 1 0" range="0 2.4"/>
              <inertial pos="0 0 -0.16" mass="3" diaginertia="0.0343 0.0343 0.00375"/>
              <geom type="capsule" fromto="0 0 -0.03 0 0 -0.30" size="0.045"/>
              <body name="right_ankle_link" pos="0 0 -0.36">
                <joint name="right_ankle_pitch" class="leg" axis="0 1 0" range="-1.0 0.8"/>
                <inertial pos="0 0 0" mass="0.5" diaginertia="0.0005 0.0005 0.0005"/>
                <body name="right_foot_link">
                  <joint name="right_ankle_roll" class="leg" axis="1 0 0" range="-0.5 0.5"/>
                  <inertial pos="0.03 0 -0.025" mass="1.1" diaginertia="0.0015 0.0045 0.0055"/>
                  <geom type="box" pos="0.03 0 -0.025" size="0.06 0.045 0.02"/>
                  <body name="right_sole" pos="0.04 0 -0.055">
                    <inertial pos="0 0 -0.0075" mass="0.2" diaginertia="0.0003 0.0008 0.0011"/>
                    <geom name="right_sole" class="sole" type="box" pos="0 0 -0.0075" size="0.11 0.06 0.0075"/>
                    <site name="right_foot_ft" pos="0 0 0"/>
                    <site name="right_foot" pos="0 0 -0.015"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
