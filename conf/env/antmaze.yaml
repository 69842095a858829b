# @package _global_
# The paper's Antmaze (Nachum et al. 2018 U-maze, scaling 8): 500 steps, gamma 0.99, optimize every 2,
# go-explore 0.01, 10M env steps; first-visit-success terminals; evaluation ends on success.
env:
  name: antmaze
  id: torchrl_mega/AntMaze-v0
  kwargs: {}
  max_episode_steps: 500
  terminate_on_success: true
  eval_success: any
  reward_offset: 0.0
  go_explore: 0.01
relabel: rfaab_1_4_3_1_1
agent:
  gamma: 0.99
train:
  total_steps: 10_000_000
  optimize_every: 2
