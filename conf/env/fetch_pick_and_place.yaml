# @package _global_
# FetchPickAndPlace-v4 (gymnasium-robotics; half the goals on the table). The paper's "hard" variant is
# env=fetch_pick_and_place_hard. Paper Fetch settings: optimize every 4, rfaab_1_5_2_1_1, gamma 0.98.
env:
  name: fetch_pick_and_place
  id: FetchPickAndPlace-v4
  kwargs: {}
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
