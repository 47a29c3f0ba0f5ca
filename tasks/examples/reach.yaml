# Each hand reaches a target within 2 cm while the robot balances on both feet.
task: reach
robot: {name: bhr10}
# Every seed starts from a slightly different place and heading.
randomize:
  robot.start.position: {offset: [[-0.05, -0.05], [0.05, 0.05]]}
  robot.start.yaw_deg: {offset: [-20.0, 20.0]}
templates:
  reach: {type: reach, duration: 1.5, done: {any: [{converged: 0.01}, {timeout: 4.0}]}}
stages:
  left:
    base: reach
    effector: left_hand
    position: [0.35, 0.25, 1.05]
    done: {any: [{effector_at: {effector: left_hand, position: [0.35, 0.25, 1.05], tolerance: 0.02}}, {timeout: 4.0}]}
  right:
    base: reach
    effector: right_hand
    position: [0.35, -0.25, 0.95]
    done: {any: [{effector_at: {effector: right_hand, position: [0.35, -0.25, 0.95], tolerance: 0.02}}, {timeout: 4.0}]}
    terminal: true
success:
  all:
    - {effector_at: {effector: left_hand, position: [0.35, 0.25, 1.05], tolerance: 0.02}}
    - {effector_at: {effector: right_hand, position: [0.35, -0.25, 0.95], tolerance: 0.02}}
    - not: fallen
failure: fallen
