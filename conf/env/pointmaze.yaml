# @package _global_
# The paper's PointMaze (Trott et al. 2019): 10x10 maze, 50 steps, the hardest exploration task.
# Paper settings: gamma 0.98, optimize every step, rfaab_1_4_3_1_1, go-explore 0.1, 2.5M env steps;
# first-visit-success terminals; evaluation episodes end on success.
env:
  name: pointmaze
  id: torchrl_mega/PointMaze-v0
  kwargs: {}
  batched: true   # BatchedPointMazeEnv: the N envs in one vectorised torch env (false: SerialEnv of the gym id)
  max_episode_steps: 50
  terminate_on_success: true
  eval_success: any
  reward_offset: 0.0
  go_explore: 0.1
relabel: rfaab_1_4_3_1_1
agent:
  gamma: 0.98
train:
  total_steps: 2_500_000
  optimize_every: 1
