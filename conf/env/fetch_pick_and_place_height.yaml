# @package _global_
# Appendix D.2: FetchPickAndPlace with desired-goal heights uniform in env.kwargs.height_range (metres above
# the table), e.g. env.kwargs.height_range=[0.3,0.45]. Other values as env=fetch_pick_and_place_hard.
env:
  name: fetch_pick_and_place_height
  id: torchrl_mega/FetchPickAndPlaceHeight-v0
  kwargs:
    height_range: [0.0, 0.45]
  max_episode_steps: 50
  terminate_on_success: false
  eval_success: final
  reward_offset: 0.0
  go_explore: 0.1
relabel: rfaab_1_5_2_1_1
agent:
  gamma: 0.98
train:
  total_steps: 5_000_000
  optimize_every: 4
