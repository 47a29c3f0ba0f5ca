# Load carrying (paper §5.1, Fig. 5): the humanoid steps up to a table, squeezes a box between
# its palms, lifts it, brings it to the torso, turns around and walks away with the load.
# Positions are metres in the stage's frame ("robot": the floor between the feet when the stage
# starts, x forward, y left, z up); angles are degrees.
task: load_carrying
description: >
  Approach the table, reach and squeeze the box with both hands, lift it, bring it to the torso,
  turn around and walk away.

robot:
  name: bhr10
  start: {position: [0.0, 0.0], yaw_deg: 0.0}

scene:
  table: {type: table, position: [0.65, 0.0], size: [0.6, 1.0], height: 0.6, friction: 1.0}
  box:
    type: box
    position: [0.5, 0.0, 0.7]        # paper default: (0.5, 0, 0.7)
    rests_on: table                  # z follows the table top
    size: [0.2, 0.2, 0.2]
    mass: 3.0
    friction: 1.0

# Paper §5.1: size 0.2 ± 0.1 m, mass 3 ± 2 kg, position ± 0.025 m per axis, yaw ± 0.3 rad.
# The box rests on the table, so its height varies with the table's (± 0.025 m).
randomize:
  scene.box.size: {offset: [-0.1, 0.1]}
  scene.box.mass: {offset: [-2.0, 2.0]}
  scene.box.position: {offset: [[-0.025, -0.025, 0.0], [0.025, 0.025, 0.0]]}
  scene.table.height: {offset: [-0.025, 0.025]}
  scene.box.yaw_deg: {offset: [-17.19, 17.19]}    # ± 0.3 rad

observation:
  depth: {camera: head, size: [64, 64], max_range: 2.0, fill: 2.0, noise: {std: 0.005, dropout: 0.01}}
  proprio: [com_position, com_velocity, trunk_orientation, trunk_angular_velocity,
            left_hand_pose, right_hand_pose, left_foot_pose, right_foot_pose,
            left_foot_force, right_foot_force, hand_load, foot_contact]   # 47 values
  stage_onehot: true

action_size: 5

templates:
  carry_walk:
    type: walk
    carry: true
    step_duration: 0.7
    action:
      dx: {dims: 0, scale: 0.05}
      dy: {dims: 1, scale: 0.03}
      dtheta_deg: {dims: 2, scale: 5.0}
    done: {any: [{converged: 0.03}, {timeout: 10.0}]}
    reward:
      stage_done: {weight: 0.5}
      fall: {weight: -5.0}

stages:
  approach:
    description: step close to the table (the box is out of reach from the start)
    type: walk
    dx: 0.10
    action:
      dx: {dims: 0, scale: 0.04, clip: [-0.06, 0.06]}
      dy: {dims: 1, scale: 0.03}
      dtheta_deg: {dims: 2, scale: 5.0}
    done: {any: [{converged: 0.02}, {timeout: 5.0}]}
    reward: {stage_done: {weight: 0.2}, fall: {weight: -5.0}}

  lean:
    description: lower and lean the CoM towards the table
    type: com_shift
    position: [0.03, 0.0, 0.72]
    duration: 1.0
    midway_init: true
    action:
      position: {dims: [0, 1, 2], scale: [0.03, 0.02, 0.04]}
    reward: {fall: {weight: -5.0}}

  pre_grasp:
    description: palms on both sides of the box, outside its faces
    type: grasp
    center: [0.32, 0.0, 0.70]        # after approach the box's centre is 0.35 m ahead of the feet: palm
    width: 0.34                      # centres 3 cm behind it keep the wrists clear of its back face
    squeeze: 0.0
    duration: 1.5
    action:
      center: {dims: [0, 1, 2], scale: 0.04, clip: [-0.06, 0.06]}
      width: {dims: 3, scale: 0.10}
      yaw_deg: {dims: 4, scale: 20.0}
    done: {any: [{converged: 0.02}, {timeout: 3.0}]}
    reward:
      hand_to: {effector: left_hand, target: box, offset: [0.0, 0.17, 0.0], weight: -1.0}
      fall: {weight: -5.0}

  squeeze:
    description: press both palms into the box faces; the hold is contact friction only
    base: pre_grasp
    width: 0.20
    squeeze: 0.02
    grip: {min_force: 100.0, max_force: 200.0}   # palms pressed deeper while they press under 100 N, till they let go
    action:
      center: {dims: [0, 1, 2], scale: 0.03, clip: [-0.05, 0.05]}
      width: {dims: 3, scale: 0.10}
      yaw_deg: {dims: 4, scale: 20.0}
    done:
      any:
        - all: [{contact: {effector: left_hand, prop: box, min_force: 20.0}},
                {contact: {effector: right_hand, prop: box, min_force: 20.0}}]
        - {timeout: 3.0}
    reward:
      stage_done: {weight: 1.0}
      fall: {weight: -5.0}

  lift:
    description: raise the box off the table
    type: lift
    offset: [0.0, 0.0, 0.15]
    duration: 1.5
    action:
      offset: {dims: [0, 1, 2], scale: 0.03}
    next:
      - {to: stand_up, when: {lifted: {prop: box, min_height: 0.03}}}
      - {to: regrasp}
    reward:
      prop_height: {prop: box, weight: 10.0}
      grip: {prop: box, max_force: 60.0, weight: 2.0}   # the palms' hold right after the lift tells the squeeze's worth
      fall: {weight: -5.0}

  regrasp:
    description: the box slipped - put it down, squeeze harder, lift again
    type: grasp
    center: [0.32, 0.0, 0.70]
    width: 0.20
    squeeze: 0.035
    duration: 1.5
    grip: {min_force: 100.0, max_force: 200.0}
    action:
      center: {dims: [0, 1, 2], scale: 0.03}
      width: {dims: 3, scale: 0.10}
    next: lift
    reward: {time: {weight: -0.1}, fall: {weight: -5.0}}

  stand_up:
    type: com_shift
    position: [0.0, 0.0, 0.80]
    duration: 1.0
    action:
      position: {dims: [0, 1, 2], scale: [0.02, 0.02, 0.03]}
    reward: {fall: {weight: -5.0}}

  bring_to_torso:
    description: hold the box against the torso
    type: hold
    center: [0.22, 0.0, 0.90]
    duration: 2.0
    midway_init: true
    action:
      center: {dims: [0, 1, 2], scale: 0.03}
    done: {any: [{converged: 0.02}, {timeout: 3.0}]}
    reward:
      stage_done: {weight: 1.0}
      fall: {weight: -5.0}

  step_back: {base: carry_walk, dx: -0.20}
  turn_1: {base: carry_walk, dtheta_deg: 90.0, midway_init: true}
  turn_2: {base: carry_walk, dtheta_deg: 90.0}

  walk_away:
    base: carry_walk
    dx: 0.60
    midway_init: true
    terminal: true
    reward:
      success: {weight: 10.0}
      progress: {axis: x, weight: 1.0}
      fall: {weight: -5.0}

success:
  all:
    - {held: {prop: box}}
    - {lifted: {prop: box, min_height: 0.05}}
    - {distance: {prop: table, min: 0.5}}
    - not: fallen
failure: {any: [fallen, {dropped: {prop: box}}, {elapsed: 60.0}]}
episode: {max_time: 90.0, max_stages: 30}

# D4PG, the paper's method 1 (eq. 6 priorities, mid-way init), sized for one actor on a 2-core
# machine (docs/training.md, "Training the paper's tasks"; docs/results.md has the run).
training:
  steps: 4000                  # stages (~12 per episode)
  actors: 1                    # the second core runs the evaluator and the learner
  samples_per_insert: 512      # two learner steps per stage: data, not the learner, is scarce
  min_replay: 300
  sigma: [0.3, 0.3, 0.3, 0.6, 0.3]   # a narrow box needs the whole width range (index 3 is the grasp width)
  policy_lr: 1.0e-4
  actor_delay: 300             # critic burn-in: the policy stays at the default FSM meanwhile
  residual_alpha: 10.0         # TD3+BC towards the zero residual; 2.5 held the grasp width near zero (results.md)
  residual_alpha_stages: {pre_grasp: 2.5}   # the default pre-grasp is sound: pull its residual to zero harder
  twin_critic: true            # clipped double Q against the critic's errors
  aux_weight: 1.0              # estimate the box pose and size from depth (paper Table 1)
  aux_stages: [pre_grasp, squeeze, regrasp]   # the estimate is trained where the grasp is decided
  aux_lr: 1.0e-3
  depth_shift: 4               # DrQ random shift
  actor_update_period: 25
  eval_period: 250
  eval_episodes: 10
  log_period: 50
  checkpoint_period: 500
  selection: {candidates: 8, episodes: 50}  # best.pt: the best of the top 8 evaluations on 50 fresh seeds
  network: {conv_stride: 4, estimator: separate}   # stride 4: 0.1 M encoder parameters (stride 1: ~10x per update)
  replay: {priority: fsm, beta_steps: 8000}
  midway_init: {p0: 0.5, decay_steps: 4000}
  focus:                       # more of the boxes the policies lost: narrow, wide and short ones
    cases:
      - {probability: 0.25, randomize: {scene.box.size: {offset: [[-0.1, -0.1, -0.1], [0.1, -0.06, 0.1]]}}}
      - {probability: 0.15, randomize: {scene.box.size: {offset: [[-0.1, 0.06, -0.1], [0.1, 0.1, 0.1]]}}}
      - {probability: 0.15, randomize: {scene.box.size: {offset: [[-0.1, -0.1, -0.1], [0.1, 0.1, -0.04]]}}}
