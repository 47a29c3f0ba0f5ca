# Walk at least 2 m forward: PlaCo plans the footsteps, a DCM stabiliser tracks them in physics.
task: walk
robot: {name: bhr10}
# Every seed starts from a slightly different place and heading.
randomize:
  robot.start.position: {offset: [[-0.05, -0.05], [0.05, 0.05]]}
  robot.start.yaw_deg: {offset: [-20.0, 20.0]}
stages:
  walk:
    type: walk
    dx: 2.2
    max_step_length: 0.15
    step_duration: 0.6
    done: {any: [{converged: 0.05}, {timeout: 25.0}]}
    next: settle
  settle:
    type: posture
    duration: 0.5
    done: {timeout: 1.0}
    terminal: true
success:
  all: [{moved: {axis: x, min: 2.0}}, {not: fallen}]
failure: fallen
