# Stand for 10 s and stay up through a lateral push on the trunk.
task: stand
robot: {name: bhr10}
# Every seed starts from a slightly different place and heading.
randomize:
  robot.start.position: {offset: [[-0.05, -0.05], [0.05, 0.05]]}
  robot.start.yaw_deg: {offset: [-20.0, 20.0]}
disturbances:
  - {at: 4.0, frame: trunk, force: [0.0, 80.0, 0.0], duration: 0.1}   # 8 N·s to the left
stages:
  stand:
    type: posture
    duration: 0.5
    done: {timeout: 10.0}
    terminal: true
success:
  all: [{not: fallen}, {moved: {axis: y, min: -0.2, max: 0.2}}]
failure: fallen
