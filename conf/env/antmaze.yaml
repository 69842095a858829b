# @package _global_
# The paper's Antmaze (Nachum et al. 2018 U-maze, scaling 8): 500 steps, gamma 0.99, optimize every 2,
# go-explore 0.01, 10M env steps; first-visit-success terminals; evaluation ends on success.
defaults:
  - /base/maze
  - _self_

env:
  name: antmaze
  id: torchrl_mega/AntMaze-v0
  max_episode_steps: 500
  go_explore: 0.01
agent:
  gamma: 0.99
train:
  total_steps: 10_000_000
  optimize_every: 2
