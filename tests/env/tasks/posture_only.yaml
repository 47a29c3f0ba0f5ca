# The posture of posture_after_reach.yaml from the start: where its palms end is the posture pose.
task: posture_only
robot: {name: bhr10}
stages:
  arms_in:
    type: posture
    joints_deg: {left_shoulder_pitch: 0.0, right_shoulder_pitch: 0.0, left_shoulder_roll: 5.0,
                 right_shoulder_roll: -5.0, left_elbow: -15.0, right_elbow: -15.0}
    duration: 1.5
    done: {timeout: 2.5}
    terminal: true
success: {not: fallen}
failure: fallen
