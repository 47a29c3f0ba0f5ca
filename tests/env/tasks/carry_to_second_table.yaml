# Pick the box up from one table, turn around, carry it to a second table, put it down there and
# step away from it.
task: carry_to_second_table
robot: {name: bhr10}
scene:
  table: {type: table, position: [0.65, 0.0], size: [0.6, 1.0], height: 0.6, friction: 1.0}
  second_table: {type: table, position: [-0.85, 0.0], size: [0.6, 1.0], height: 0.6, friction: 1.0}
  box: {type: box, position: [0.5, 0.0, 0.7], rests_on: table, size: [0.2, 0.2, 0.2], mass: 2.0, friction: 1.0}
templates:
  carry_walk: {type: walk, carry: true, step_duration: 0.7, done: {any: [{converged: 0.03}, {timeout: 10.0}]}}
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
  lift: {type: lift, offset: [0.0, 0.0, 0.10], duration: 1.5}
  stand_up: {type: com_shift, position: [0.0, 0.0, 0.80], duration: 1.0}
  bring_to_torso: {type: hold, center: [0.22, 0.0, 0.90], duration: 2.0, done: {any: [{converged: 0.02}, {timeout: 3.0}]}}
  step_back: {base: carry_walk, dx: -0.20}
  turn_1: {base: carry_walk, dtheta_deg: 90.0}
  turn_2: {base: carry_walk, dtheta_deg: 90.0}
  to_second_table: {base: carry_walk, dx: 0.35}
  lean_again: {type: com_shift, position: [0.03, 0.0, 0.72], duration: 1.0}
  put_down: {type: place, center: [0.36, 0.0, 0.70], done: {any: [{converged: 0.03}, {timeout: 6.0}]}}
  back_off: {type: release, retreat: [-0.30, 0.0, 0.0], let_go: false}
  step_away: {base: carry_walk, dx: -0.15}
  stand_again: {type: com_shift, position: [0.0, 0.0, 0.80], duration: 1.0}
  arms_in: {type: posture, duration: 1.5, done: {timeout: 2.0}, terminal: true}
success: {all: [{rests_on: {prop: box, on: second_table}}, {not: fallen}]}
failure: {any: [fallen, {dropped: {prop: box}}]}
