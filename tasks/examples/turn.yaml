# Turn in place by at least 90 degrees.
task: turn
robot: {name: bhr10}
# Every seed starts from a slightly different place and heading.
randomize:
  robot.start.position: {offset: [[-0.05, -0.05], [0.05, 0.05]]}
  robot.start.yaw_deg: {offset: [-20.0, 20.0]}
stages:
  turn:
    type: walk
    dtheta_deg: 100.0
    max_step_turn_deg: 20.0
    done: {any: [{converged: 0.05}, {timeout: 20.0}]}
    next: settle
  settle:
    type: posture
    duration: 0.5
    done: {timeout: 1.0}
    terminal: true
success:
  all: [{turned: {min_deg: 90.0}}, {moved: {axis: x, min: -0.15, max: 0.15}}, {not: fallen}]
failure: fallen
