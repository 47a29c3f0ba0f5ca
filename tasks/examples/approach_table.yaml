# A stage correction only depth can tell: walk up to 0.55 m (+-5 cm) from a table whose distance
# varies by +-15 cm. The default FSM walks 0.25 m and succeeds only when the table happens to be
# near its nominal place (~30 %); the policy must read the table's distance from the depth image
# and lengthen or shorten the walk (dx +- 0.15 m). `locoman train tasks/examples/approach_table.yaml`
# learns it in ~500 stages (tests/rl/test_learning.py; docs/results.md).
task: approach_table
robot: {name: bhr10}
scene:
  table: {type: table, position: [0.8, 0.0], size: [0.4, 1.0], height: 0.7}
randomize:
  scene.table.position: {offset: [[-0.15, 0.0], [0.15, 0.0]]}
observation:
  depth: {camera: head, size: [32, 32], max_range: 2.0, fill: 2.0}
  proprio: [com_position]
action_size: 1
stages:
  approach:
    type: walk
    dx: 0.25
    step_duration: 0.5
    action:
      dx: {dims: 0, scale: 0.15}
    done: {any: [{converged: 0.02}, {timeout: 5.0}]}
    terminal: true
    reward:
      hand_to: {effector: trunk, target: table, offset: [-0.55, 0.0, 0.0], weight: -5.0}
      success: {weight: 1.0}
success:
  all:
    - {distance: {prop: table, min: 0.5, max: 0.6}}
    - not: fallen
failure: fallen
training:
  steps: 500
  actors: 0                    # one actor in the learner process: the run is reproducible
  min_replay: 100
  batch_size: 64
  samples_per_insert: 128      # two learner steps per stage
  sigma: 0.3
  policy_lr: 1.0e-4
  actor_delay: 100
  residual_alpha: 1.0
  twin_critic: true
  aux_weight: 1.0
  depth_shift: 2
  eval_period: 100
  eval_episodes: 20
  log_period: 100
  checkpoint_period: 500
  network: {conv_stride: 4}
