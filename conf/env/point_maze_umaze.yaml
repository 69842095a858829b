# @package _global_
# gymnasium-robotics PointMaze_UMaze-v3 (a MuJoCo ball, not the paper's PointMaze: that is env=pointmaze).
# Its sparse reward is 0 / 1: reward_offset -1 makes it -1 / 0. Maze settings of the paper: optimize every
# step, first-visit-success terminals, evaluation success at any step.
env:
  name: point_maze_umaze
  id: PointMaze_UMaze-v3
  kwargs:
    continuing_task: true
    reset_target: false
  max_episode_steps: 300
  terminate_on_success: true
  eval_success: any
  reward_offset: -1.0
  go_explore: 0.1
relabel: rfaab_1_4_3_1_1
agent:
  gamma: 0.99
train:
  total_steps: 1_000_000
  optimize_every: 1
