# @package _global_
# The paper's FetchStack2: both blocks must move to a stack at a new place; success on the last step.
# Paper settings: gamma 0.98, optimize every 10, rfaab_1_5_2_1_1, 10M env steps; never done.
# The more stable variant of appendix D.4: agent.action_l2=0.01 agent.target_update_every=10 agent.grad_clip=null
# env.kwargs default to the authors' reference code (which made the paper's figures): goals in a 20 cm
# square around the gripper's start, block heights clamped at the table, absolute block velocities.
# Appendix C.1's 30 cm square at the table centre: env.kwargs.goal_region=appendix. The earlier rule
# keeping goals 7.5 cm from the blocks' starts (in neither version): env.kwargs.min_goal_block_distance=0.075.
env:
  name: fetch_stack2
  id: torchrl_mega/FetchStack2-v0
  kwargs:
    goal_region: reference
    target_range: null  # null: the region's half-width (0.10 reference, 0.15 appendix)
    clamp_block_height: true
    relative_block_velocity: false
    min_goal_block_distance: 0.0
  max_episode_steps: 50
  terminate_on_success: false
  eval_success: final
  reward_offset: 0.0
  go_explore: 0.1
relabel: rfaab_1_5_2_1_1
agent:
  gamma: 0.98
train:
  total_steps: 10_000_000
  optimize_every: 10
