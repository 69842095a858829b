# @package _global_
# FetchPush-v4 (gymnasium-robotics) with the paper's Fetch settings (as FetchPickAndPlace: optimize every 4,
# rfaab_1_5_2_1_1, gamma 0.98). Paper-size networks; see conf/experiment for CPU-sized variants.
defaults:
  - /base/fetch
  - _self_

env:
  name: fetch_push
  id: FetchPush-v4
train:
  total_steps: 1_000_000
