# @package _global_
# The paper's PointMaze (Trott et al. 2019): 10x10 maze, 50 steps, the hardest exploration task.
# Paper settings: gamma 0.98, optimize every step, rfaab_1_4_3_1_1, go-explore 0.1, 2.5M env steps;
# first-visit-success terminals (relabeled transitions stop bootstrapping at success); evaluation episodes run
# their full 50 steps and count success at any step.
defaults:
  - /base/maze
  - _self_

env:
  name: pointmaze
  id: torchrl_mega/PointMaze-v0
  batched: true
train:
  total_steps: 2_500_000
