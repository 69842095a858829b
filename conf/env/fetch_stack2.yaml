# @package _global_
# The paper's FetchStack2: both blocks must move to a stack at a new place; success on the last step.
# Paper settings: gamma 0.98, optimize every 10, rfaab_1_5_2_1_1, 10M env steps; never done.
# The more stable variant of appendix D.4: agent.action_l2=0.01 agent.target_update_every=10 agent.grad_clip=null
# env.kwargs default to the authors' reference code (which made the paper's figures): goals in a 20 cm
# square around the gripper's start, block heights clamped at the table, absolute block velocities.
# Appendix C.1's 30 cm square at the table centre: env.kwargs.goal_region=appendix. The earlier rule
# keeping goals 7.5 cm from the blocks' starts (in neither version): env.kwargs.min_goal_block_distance=0.075.
defaults:
  - /base/fetch
  - _self_

env:
  name: fetch_stack2
  id: torchrl_mega/FetchStack2-v0
  kwargs:
    goal_region: reference
    target_range: null
    clamp_block_height: true
    relative_block_velocity: false
    min_goal_block_distance: 0.0
train:
  total_steps: 10_000_000
  optimize_every: 10
