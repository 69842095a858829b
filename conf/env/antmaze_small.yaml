# @package _global_
# Appendix D.5: the Antmaze at the size of Florensa et al. (2018) (scaling 2), goal region scaled alike.
# kwargs.goal_distribution=coverage draws goals from Florensa's coverage grid over the corridor instead.
# The appendix gives no budget for it: 1M env steps here. Other values as env=antmaze.
defaults:
  - /base/maze
  - _self_

env:
  name: antmaze_small
  id: torchrl_mega/AntMazeSmall-v0
  max_episode_steps: 500
  go_explore: 0.01
agent:
  gamma: 0.99
train:
  total_steps: 1_000_000
  optimize_every: 2
