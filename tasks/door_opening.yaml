# Door opening (paper §5.2, Fig. 7): the humanoid presses the lever handle, pushes the door open
# with its arms alternately while stepping forward, and walks through.
# Positions are metres in the stage's frame ("robot": the floor between the feet when the stage
# starts, x forward, y left, z up); angles are degrees.
task: door_opening
description: >
  Reach and turn the lever handle, push the door open with the arms alternately while stepping
  forward, walk through the doorway.

robot:
  name: bhr10
  start: {position: [0.0, 0.0], yaw_deg: 0.0}

scene:
  door:
    type: door
    position: [0.75, 0.0]            # doorway centre at the floor, 0.75 m ahead
    leaf: {width: 0.9, height: 2.0, thickness: 0.04, mass: 20.0}
    hinge: {side: left, damping: 20.0, frictionloss: 10.0, opens: push}   # opens only as far as pushed
    handle: {height: 1.0, length: 0.12, inset: 0.07, stiffness: 2.0, release_deg: 25.0}
    latch: true

# Paper §5.2: the robot spawns in a 20 cm x 5 cm rectangle with ±15° of yaw.
randomize:
  robot.start.position: {offset: [[-0.10, -0.025], [0.10, 0.025]]}
  robot.start.yaw_deg: {offset: [-15.0, 15.0]}

observation:
  depth: {camera: head, size: [64, 64], max_range: 2.0, fill: 2.0, noise: {std: 0.005, dropout: 0.01}}
  proprio: [com_position, com_velocity, trunk_orientation, trunk_angular_velocity,
            left_hand_pose, right_hand_pose, left_foot_pose, right_foot_pose,
            left_foot_force, right_foot_force, hand_load, foot_contact]   # 47 values
  stage_onehot: true

action_size: 4

templates:
  step_forward:
    type: walk
    dx: 0.15
    step_duration: 0.6
    action:
      dx: {dims: 0, scale: 0.05, clip: [-0.08, 0.08]}
      dy: {dims: 1, scale: 0.03}
      dtheta_deg: {dims: 2, scale: 5.0}
    done: {any: [{converged: 0.02}, {timeout: 6.0}]}
    reward:
      progress: {axis: x, weight: 2.0}
      stage_done: {weight: 0.2}
      fall: {weight: -5.0}
  push_right:
    type: push
    effector: right_hand
    position: [0.52, -0.20, 1.05]
    direction: [1.0, 0.0, 0.0]
    distance: 0.15
    max_speed: 0.15
    duration: 1.5
    action:
      position: {dims: [0, 1, 2], scale: 0.05, clip: [-0.08, 0.08]}
      distance: {dims: 3, scale: 0.05, clip: [-0.1, 0.1]}
    done: {any: [{converged: 0.02}, {timeout: 3.0}]}
    reward:
      door_opening: {prop: door, weight: 3.0}
      stage_done: {weight: 0.2}
      fall: {weight: -5.0}
  push_left:
    base: push_right
    effector: left_hand
    position: [0.52, 0.20, 1.05]
  release_both:
    type: release
    effectors: [left_hand, right_hand]
    retreat: [-0.20, 0.0, -0.10]
    duration: 1.5
    done: {any: [{converged: 0.02}, {timeout: 3.0}]}
    reward: {stage_done: {weight: 0.1}, fall: {weight: -5.0}}

stages:
  approach:
    description: step up to the door; the policy corrects the random spawn pose
    base: step_forward
    dx: 0.10
    # wide enough to undo the spawn pose (20 cm x 5 cm, +-15 deg): the template's 8 cm / 3 cm / 5 deg
    # were not (docs/results.md, "What stage corrections can reach")
    action:
      dx: {dims: 0, scale: 0.10, clip: [-0.10, 0.10]}
      dy: {dims: 1, scale: 0.08}
      dtheta_deg: {dims: 2, scale: 20.0}
    reward:
      # where the unrandomised robot stands after this step: 0.52 m before the lever, 0.30 m to
      # its left, facing the door (a dense signal for the correction; success comes 13 stages later)
      stance_to: {target: door.handle, offset: [-0.52, 0.30], heading_deg: 0.0, weight: -4.0}

  raise_hand:
    description: right palm above the lever (approach it from above, not from the side)
    type: reach
    effector: right_hand
    position: [0.42, -0.30, 1.20]
    duration: 1.2
    midway_init: true
    action:
      position: {dims: [0, 1, 2], scale: 0.05, clip: [-0.10, 0.10]}
    done: {any: [{converged: 0.02}, {timeout: 3.0}]}
    reward:
      hand_to: {effector: right_hand, target: door.handle, offset: [0.0, 0.0, 0.15], weight: -2.0}
      fall: {weight: -5.0}

  press_handle:
    description: palm down on the lever until the latch releases
    type: turn_handle
    effector: right_hand
    position: [0.55, -0.30, 1.02]
    press: 0.07
    duration: 1.5
    action:
      position: {dims: [0, 1, 2], scale: 0.04, clip: [-0.08, 0.08]}
      press: {dims: 3, scale: 0.03, clip: [-0.04, 0.04]}
    done: {any: [{handle_angle: {prop: door, min_deg: 25.0}}, {timeout: 3.0}]}
    next:
      - {to: push_unlatched, when: {handle_angle: {prop: door, min_deg: 25.0}}}
      - {to: retry_handle}
    reward:
      stage_done: {weight: 1.0}
      hand_to: {effector: right_hand, target: door.handle, weight: -1.0}
      fall: {weight: -5.0}

  retry_handle:
    description: "missed the lever: lift the palm again and retry"
    type: reach
    effector: right_hand
    position: [0.48, -0.30, 1.15]
    duration: 1.0
    action:
      position: {dims: [0, 1, 2], scale: 0.05, clip: [-0.10, 0.10]}
    next: press_handle
    reward: {time: {weight: -0.1}, fall: {weight: -5.0}}

  push_unlatched:
    description: keep the lever down and push the leaf well off its latch
    base: push_right
    position: [0.60, -0.30, 1.00]
    distance: 0.20
    done: {any: [{door_angle: {prop: door, min_deg: 12.0}}, {timeout: 3.0}]}

  release_handle:
    description: lift the palm off the lever (pulling back would drag the door shut)
    base: release_both
    effectors: [right_hand]
    retreat: [0.0, 0.0, 0.08]

  step_1: {base: step_forward, dx: 0.25, midway_init: true}
  push_left_1: {base: push_left, position: [0.40, 0.20, 1.00], distance: 0.20}
  release_left_1: {base: release_both, effectors: [left_hand]}
  step_2: {base: step_forward}
  push_right_2: {base: push_right, position: [0.38, 0.02, 1.10], distance: 0.20}
  release_right_2: {base: release_both, effectors: [right_hand]}

  arms_in:
    description: arms down along the body to pass the doorway
    type: posture
    joints_deg: {left_shoulder_pitch: 0.0, right_shoulder_pitch: 0.0, left_shoulder_roll: 5.0,
                 right_shoulder_roll: -5.0, left_elbow: -15.0, right_elbow: -15.0}
    duration: 1.5
    done: {timeout: 2.5}
    midway_init: true
    reward: {fall: {weight: -5.0}}

  walk_through:
    description: through the doorway, right of the open leaf
    base: step_forward
    dx: 0.6
    dy: -0.1
    done: {any: [{converged: 0.03}, {timeout: 12.0}]}
    reward:
      progress: {axis: x, weight: 2.0}
      success: {weight: 10.0}
      fall: {weight: -5.0}
    terminal: true

success:
  all:
    - {door_angle: {prop: door, min_deg: 60.0}}
    - {past: {prop: door, min_distance: 0.3}}
    - not: fallen
failure: {any: [fallen, {elapsed: 90.0}]}
episode: {max_time: 120.0, max_stages: 40}

# D4PG, the paper's method 1 (eq. 6 priorities, mid-way init), sized for one actor on a 2-core
# machine (docs/training.md, "Training the paper's tasks"; docs/results.md has the run).
training:
  steps: 4500                  # stages (~14 per episode; the shipped run: 4500, 40 min)
  actors: 1                    # the second core runs the evaluator and the learner
  samples_per_insert: 512      # two learner steps per stage: data, not the learner, is scarce
  min_replay: 300
  sigma: 0.2
  policy_lr: 1.0e-4
  actor_delay: 300             # critic burn-in: the policy stays at the default FSM meanwhile
  residual_alpha: 2.5          # TD3+BC (its alpha) towards the zero residual (the default FSM)
  twin_critic: true            # clipped double Q against the critic's errors
  aux_weight: 1.0              # estimate the handle position and the door's angles from depth
  asymmetric_critic: true      # the critic reads the true handle position and door angles
  depth_shift: 4               # DrQ random shift
  actor_update_period: 25
  eval_period: 500            # 10 episodes per 250 stages: a third of the simulation time
  eval_episodes: 10
  log_period: 50
  checkpoint_period: 500
  network: {conv_stride: 4}    # 0.1 M encoder parameters; stride 1 (1.6 M) costs ~10x per update
  replay: {priority: fsm, beta_steps: 6000}
  midway_init: {p0: 0.5, decay_steps: 3000}
