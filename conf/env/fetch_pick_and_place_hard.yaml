# @package _global_
# The paper's FetchPickAndPlace (hard): every desired goal 20-45 cm above the table.
# Paper settings: gamma 0.98, optimize every 4, rfaab_1_5_2_1_1, 5M env steps; never done; final-step success.
defaults:
  - /base/fetch
  - _self_

env:
  name: fetch_pick_and_place_hard
  id: torchrl_mega/FetchPickAndPlaceHard-v0
train:
  total_steps: 5_000_000
