# Squeeze the box where it stands on the table, then open the palms away from it and keep them
# there (release with let_go: false), release again, and hold still.
task: release_box
robot: {name: bhr10}
scene:
  table: {type: table, position: [0.65, 0.0], size: [0.6, 1.0], height: 0.6, friction: 1.0}
  box: {type: box, position: [0.5, 0.0, 0.7], rests_on: table, size: [0.2, 0.2, 0.2], mass: 2.0, friction: 1.0}
templates:
  open_up: {type: release, open: 0.05, retreat: [0.0, 0.0, 0.05], let_go: false, duration: 1.0}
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
    squeeze: 0.035
    done:
      any:
        - all: [{contact: {effector: left_hand, prop: box, min_force: 20.0}},
                {contact: {effector: right_hand, prop: box, min_force: 20.0}}]
        - {timeout: 3.0}
  open_1: {base: open_up}
  open_2: {base: open_up}
  wait: {type: posture, hands: keep, done: {timeout: 2.0}, terminal: true}
success: {not: fallen}
failure: {any: [fallen, {dropped: {prop: box}}]}
