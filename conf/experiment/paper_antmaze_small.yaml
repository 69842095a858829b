# @package _global_
# Appendix D.5 / Figure 13: HER and MEGA on the Antmaze of Florensa et al. (2018)'s size, desired goals drawn
# from their coverage grid (so test success is their coverage objective); 3 seeds. Needs a GPU:
#   python train.py -m +experiment=paper_antmaze_small device=cuda
defaults:
  - override /env: antmaze_small

env:
  kwargs:
    goal_distribution: coverage

hydra:
  sweeper:
    params:
      selector: env,mega
      seed: 0,1,2
