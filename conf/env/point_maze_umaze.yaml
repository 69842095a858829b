# @package _global_
# gymnasium-robotics PointMaze_UMaze-v3 (a MuJoCo ball, not the paper's PointMaze: that is env=pointmaze).
# Its sparse reward is 0 / 1: reward_offset -1 makes it -1 / 0. Maze settings of the paper: optimize every
# step, first-visit-success terminals, evaluation success at any step.
defaults:
  - /base/maze
  - _self_

env:
  name: point_maze_umaze
  id: PointMaze_UMaze-v3
  kwargs:
    continuing_task: true
    reset_target: false
  max_episode_steps: 300
  reward_offset: -1.0
agent:
  gamma: 0.99
train:
  total_steps: 1_000_000
