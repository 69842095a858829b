# @package _global_
# Appendix D.2: FetchPickAndPlace with desired-goal heights uniform in env.kwargs.height_range (metres above
# the table), e.g. env.kwargs.height_range=[0.3,0.45]. Other values as env=fetch_pick_and_place_hard.
defaults:
  - /base/fetch
  - _self_

env:
  name: fetch_pick_and_place_height
  id: torchrl_mega/FetchPickAndPlaceHeight-v0
  kwargs:
    height_range: [0.0, 0.45]
train:
  total_steps: 5_000_000
