# Wave hello with the right hand: the `wave` stage type and the `hand_above` predicate come from
# the locoman-wave plugin (`pip install examples/plugin`, then
# `locoman run examples/plugin/tasks/wave.yaml`; docs/extending.md).
task: wave
description: Raise the right hand above the shoulder and wave twice while balancing.
robot: {name: bhr10}
action_size: 2
randomize:
  robot.start.yaw_deg: {offset: [-15.0, 15.0]}
stages:
  wave:
    type: wave
    effector: right_hand
    height: 1.25
    waves: 2
    action:
      height: {dims: 0, scale: 0.05}
      amplitude: {dims: 1, scale: 0.03}
    done: {any: [{converged: 0.03}, {timeout: 8.0}]}
    terminal: true
success:
  all:
    - {hand_above: {effector: right_hand, height: 1.2}}
    - not: fallen
failure: fallen
