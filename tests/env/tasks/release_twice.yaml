# Both palms reach forward and let go (the arms return to the posture); a second release then
# takes the free palms from where they are, moves them and keeps them there.
task: release_twice
robot: {name: bhr10}
templates:
  reach: {type: reach, duration: 1.0, done: {any: [{converged: 0.01}, {timeout: 3.0}]}}
stages:
  left: {base: reach, effector: left_hand, position: [0.30, 0.25, 1.00]}
  right: {base: reach, effector: right_hand, position: [0.30, -0.25, 1.00]}
  let_go: {type: release, retreat: [-0.05, 0.0, 0.0]}
  again: {type: release, retreat: [0.05, 0.0, 0.10], let_go: false}
  wait: {type: posture, hands: keep, done: {timeout: 2.0}, terminal: true}
success: {not: fallen}
failure: fallen
