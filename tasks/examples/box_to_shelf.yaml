# Pick the box up from the table, side-step left to the shelf beside it and put the box on the shelf.
task: box_to_shelf
robot: {name: bhr10}
scene:
  table: {type: table, position: [0.65, 0.0], size: [0.6, 0.6], height: 0.6}
  shelf: {type: shelf, position: [0.6, 0.75], size: [0.35, 0.6], height: 0.65}
  box: {type: box, rests_on: table, position: [0.5, 0.0, 0.7], size: [0.2, 0.2, 0.2], mass: 2.0}
randomize:                         # what the robot does not know: where the box is, its yaw and mass
  scene.box.position: {offset: [[-0.03, -0.03, 0.0], [0.03, 0.03, 0.0]]}
  scene.box.yaw_deg: {offset: [-10, 10]}
  scene.box.mass: {uniform: [1.5, 3.0]}
observation:                       # what the policy sees after each stage
  depth: {camera: head, size: [32, 32], max_range: 2.0, fill: 2.0}
  proprio: [com_position, left_hand_pose, right_hand_pose]
action_size: 2                     # a[0], a[1]: where the palms close on the box, x and y
stages:
  approach: {type: walk, dx: 0.10, done: {any: [{converged: 0.02}, {timeout: 5.0}]}}
  lean: {type: com_shift, position: [0.03, 0.0, 0.72], duration: 1.0}
  pre_grasp:                       # palms 7 cm outside the box's side faces
    type: grasp
    center: [0.32, 0.0, 0.70]
    width: 0.34
    squeeze: 0.0
    duration: 1.5
    action:                        # the grasp centre +-3 cm (the squeeze inherits it with base:)
      center.x: {dims: 0, scale: 0.03}
      center.y: {dims: 1, scale: 0.03}
    done: {any: [{converged: 0.02}, {timeout: 3.0}]}
  squeeze:                         # then onto them, 3.5 cm inside: friction holds the box
    base: pre_grasp
    width: 0.20
    squeeze: 0.035
    done:
      any:
        - all: [{contact: {effector: left_hand, prop: box, min_force: 20.0}},
                {contact: {effector: right_hand, prop: box, min_force: 20.0}}]
        - {timeout: 3.0}
  lift: {type: lift, offset: [0.0, 0.0, 0.12], duration: 1.5, done: {any: [{converged: 0.02}, {timeout: 3.0}]}}
  stand_up: {type: com_shift, position: [0.0, 0.0, 0.80], duration: 1.0}
  to_shelf: {type: walk, carry: true, dy: 0.75, step_duration: 0.7, done: {any: [{converged: 0.03}, {timeout: 15.0}]}}
  put_down: {type: place, center: [0.36, 0.0, 0.75]}   # the board's top (0.65) + half the box
  back_off: {type: release, retreat: [-0.30, 0.0, 0.0], let_go: false}
  stand_again: {type: com_shift, position: [0.0, 0.0, 0.80], duration: 1.0}
  arms_in:
    type: posture
    duration: 1.5
    done: {timeout: 2.0}
    terminal: true
    reward: {success: {weight: 1.0}, fall: {weight: -1.0}}
success:
  all:
    - {rests_on: {prop: box, on: shelf}}
    - {was_held: {prop: box}}
    - not: fallen
failure: {any: [fallen, {dropped: {prop: box}}]}
training:
  actors: 0                        # one actor in the learner process
  min_replay: 20
  batch_size: 16
  eval_period: 20
  eval_episodes: 2
  log_period: 10
  network: {conv_stride: 4}
