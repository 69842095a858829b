# @package _global_
# FetchPush-v4 (gymnasium-robotics) with the paper's Fetch settings (as FetchPickAndPlace: optimize every 4,
# rfaab_1_5_2_1_1, gamma 0.98). Paper-size networks; see conf/experiment for CPU-sized variants.
env:
  name: fetch_push
  id: FetchPush-v4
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
  total_steps: 1_000_000
  optimize_every: 4
