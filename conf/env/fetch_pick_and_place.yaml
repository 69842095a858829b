# @package _global_
# FetchPickAndPlace-v4 (gymnasium-robotics; half the goals on the table). The paper's "hard" variant is
# env=fetch_pick_and_place_hard. Paper Fetch settings: optimize every 4, rfaab_1_5_2_1_1, gamma 0.98.
defaults:
  - /base/fetch
  - _self_

env:
  name: fetch_pick_and_place
  id: FetchPickAndPlace-v4
train:
  total_steps: 5_000_000
