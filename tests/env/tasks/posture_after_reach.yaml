# Both palms reach forward, then a posture stage brings the arms back along the body: with
# `hands: posture` (the default) it overrides the reach targets.
task: posture_after_reach
robot: {name: bhr10}
templates:
  reach: {type: reach, duration: 1.0, done: {any: [{converged: 0.01}, {timeout: 3.0}]}}
stages:
  left: {base: reach, effector: left_hand, position: [0.35, 0.25, 1.05]}
  right: {base: reach, effector: right_hand, position: [0.35, -0.25, 0.95]}
  arms_in:
    type: posture
    joints_deg: {left_shoulder_pitch: 0.0, right_shoulder_pitch: 0.0, left_shoulder_roll: 5.0,
                 right_shoulder_roll: -5.0, left_elbow: -15.0, right_elbow: -15.0}
    duration: 1.5
    done: {timeout: 2.5}
    terminal: true
success: {not: fallen}
failure: fallen
