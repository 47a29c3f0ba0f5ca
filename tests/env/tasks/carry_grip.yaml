# Squeeze the box lightly, lift it, bring it to the torso and turn by 90° with it; the squeeze's
# `grip` keeps each palm's force within [min_force, max_force] (tests/env/test_manipulation_stages.py).
task: carry_grip
robot: {name: bhr10}
scene:
  table: {type: table, position: [0.65, 0.0], size: [0.6, 1.0], height: 0.6, friction: 1.0}
  box: {type: box, position: [0.5, 0.0, 0.7], rests_on: table, size: [0.2, 0.2, 0.2], mass: 1.5, friction: 1.0}
stages:
  approach: {type: walk, dx: 0.10, done: {any: [{converged: 0.02}, {timeout: 5.0}]}}
  lean: {type: com_shift, position: [0.03, 0.0, 0.72], duration: 1.0}
  pre_grasp:
    type: grasp
    center: [0.32, 0.0, 0.70]
    width: 0.34
    squeeze: 0.0
    duration: 1.5
    done: {any: [{converged: 0.02}, {timeout: 3.0}]}
  squeeze:
    base: pre_grasp
    width: 0.20
    squeeze: 0.01
    grip: {min_force: 100.0, max_force: 200.0}
    done:
      any:
        - all: [{contact: {effector: left_hand, prop: box, min_force: 20.0}},
                {contact: {effector: right_hand, prop: box, min_force: 20.0}}]
        - {timeout: 3.0}
  lift: {type: lift, offset: [0.0, 0.0, 0.10], duration: 1.5}
  stand_up: {type: com_shift, position: [0.0, 0.0, 0.80], duration: 1.0}
  bring_to_torso: {type: hold, center: [0.22, 0.0, 0.90], duration: 2.0, done: {any: [{converged: 0.02}, {timeout: 3.0}]}}
  turn:
    type: walk
    carry: true
    dtheta_deg: 90.0
    step_duration: 0.7
    done: {any: [{converged: 0.03}, {timeout: 10.0}]}
    terminal: true
success: {all: [{held: {prop: box}}, {not: fallen}]}
failure: {any: [fallen, {dropped: {prop: box}}]}
