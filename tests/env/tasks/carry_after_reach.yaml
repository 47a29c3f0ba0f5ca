# Hands placed by reach stages (no grasp), then carried through two walks: the second walk must
# keep the hands where the first left them (fixed to the trunk), not fall.
task: carry_after_reach
robot: {name: bhr10}
templates:
  reach: {type: reach, duration: 1.0, done: {any: [{converged: 0.01}, {timeout: 3.0}]}}
  carry: {type: walk, carry: true, dx: 0.15, done: {any: [{converged: 0.03}, {timeout: 8.0}]}}
stages:
  left: {base: reach, effector: left_hand, position: [0.30, 0.20, 0.95]}
  right: {base: reach, effector: right_hand, position: [0.30, -0.20, 0.95]}
  walk_1: {base: carry}
  walk_2: {base: carry}
  walk_3: {base: carry, terminal: true}
success: {all: [{moved: {axis: x, min: 0.35}}, {not: fallen}]}
failure: fallen
