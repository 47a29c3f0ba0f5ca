# BHR10 stand-in: what locoman needs beyond the kinematics and dynamics in bhr10.xml.
# Joint names and position limits come from the model file; everything here is cross-checked
# against it by `locoman.robot.description.load_robot_description`.
name: bhr10
model: bhr10.xml
summary: Position-controlled biped, 1.6 m, 62 kg, 26 joints (6 per leg, 7 per arm), paper Fig. 9.

# Frames a task file may name (each is a body or a site of the model).
frames:
  trunk: floating base at the pelvis centre (x forward, z up)
  chest: upper torso, rigidly fixed to the trunk (no waist joint)
  head: head, rigidly fixed to the chest
  head_camera: depth camera optical frame (MuJoCo convention, looks along -z, y up)
  imu: trunk IMU
  left_foot: sole centre of the left foot, z up, x forward
  right_foot: sole centre of the right foot, z up, x forward
  left_hand: centre of the left paddle hand (axes of the hand; world-aligned at the zero posture)
  right_hand: centre of the right paddle hand
  left_palm: left palm surface centre, z = outward normal (faces -y at the zero posture)
  right_palm: right palm surface centre, z = outward normal (faces +y at the zero posture)

feet: {left: left_foot, right: right_foot}
hands: {left: left_hand, right: right_hand}
palms: {left: left_palm, right: right_palm}

chains:
  left_leg: [left_hip_yaw, left_hip_roll, left_hip_pitch, left_knee, left_ankle_pitch, left_ankle_roll]
  right_leg: [right_hip_yaw, right_hip_roll, right_hip_pitch, right_knee, right_ankle_pitch, right_ankle_roll]
  left_arm: [left_shoulder_pitch, left_shoulder_roll, left_shoulder_yaw, left_elbow,
             left_wrist_yaw, left_wrist_pitch, left_wrist_roll]
  right_arm: [right_shoulder_pitch, right_shoulder_roll, right_shoulder_yaw, right_elbow,
              right_wrist_yaw, right_wrist_pitch, right_wrist_roll]

contact_surfaces:
  left_foot: {frame: left_foot, geom: left_sole, size: [0.22, 0.12], friction: 1.0}
  right_foot: {frame: right_foot, geom: right_sole, size: [0.22, 0.12], friction: 1.0}
  # Thin pad on two passive spring hinges so the palm conforms to a box face (DESIGN 5b);
  # the simulator adds it at the palm site and takes its mass out of the hand.
  # The pad overhangs the 0.10 x 0.14 m paddle so that a tilted pad never lets the paddle's edge
  # touch the box; its surface lies `thickness` beyond the palm frame, along the frame's z.
  left_palm: {frame: left_palm, size: [0.12, 0.16], friction: 1.0,
              pad: {thickness: 0.01, mass: 0.05, stiffness: 3.0, damping: 0.05, range: 0.25}}
  right_palm: {frame: right_palm, size: [0.12, 0.16], friction: 1.0,
               pad: {thickness: 0.01, mass: 0.05, stiffness: 3.0, damping: 0.05, range: 0.25}}

sensors:
  left_foot_ft: {type: force_torque, site: left_foot_ft}
  right_foot_ft: {type: force_torque, site: right_foot_ft}
  imu: {type: imu, site: imu}

camera:
  name: head
  site: head_camera
  width: 64            # the policy's depth image (paper Fig. 4)
  height: 64
  fovy_deg: 58.0       # vertical field of view; fx = fy = height / (2 tan(fovy / 2)), centred
  depth_range: [0.1, 2.0]   # the paper masks depth beyond 2.0 m

# Joint angles (rad) of the standing posture; joints not listed are 0.
default_posture:
  left_hip_pitch: -0.35
  left_knee: 0.70
  left_ankle_pitch: -0.35
  right_hip_pitch: -0.35
  right_knee: 0.70
  right_ankle_pitch: -0.35
  left_shoulder_roll: 0.15
  right_shoulder_roll: -0.15
  left_elbow: -0.40
  right_elbow: -0.40

# Servo gains (N·m/rad, N·m·s/rad), first matching glob pattern wins. Legs kp 3000 / kv 75 walked
# in DESIGN 3; arms kp 1000 keep a box squeeze compliant (DESIGN 5b).
gains:
  - {joints: "*_hip_*", kp: 3000, kv: 75}
  - {joints: "*_knee", kp: 3000, kv: 75}
  - {joints: "*_ankle_*", kp: 3000, kv: 75}
  - {joints: "*_shoulder_*", kp: 1000, kv: 30}
  - {joints: "*_elbow", kp: 1000, kv: 30}
  - {joints: "*_wrist_*", kp: 400, kv: 10}

# Velocity (rad/s) and torque (N·m) limits, first matching glob pattern wins.
limits:
  - {joints: "*_hip_yaw", velocity: 8.0, torque: 150}
  - {joints: "*_hip_roll", velocity: 8.0, torque: 250}
  - {joints: "*_hip_pitch", velocity: 10.0, torque: 300}
  - {joints: "*_knee", velocity: 10.0, torque: 300}
  - {joints: "*_ankle_pitch", velocity: 10.0, torque: 200}
  - {joints: "*_ankle_roll", velocity: 8.0, torque: 120}
  - {joints: "*_shoulder_*", velocity: 6.0, torque: 80}
  - {joints: "*_elbow", velocity: 6.0, torque: 60}
  - {joints: "*_wrist_*", velocity: 6.0, torque: 20}
