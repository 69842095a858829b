# @package _global_
# Appendix C "Density Modeling" / Figure 8: MEGA on PointMaze with each density model (KDE, RealNVP flow, RND),
# 3 seeds, at the paper's PointMaze settings. Needs a GPU:
#   python train.py -m +experiment=paper_density_pointmaze device=cuda
defaults:
  - override /env: pointmaze
  - override /selector: mega

hydra:
  sweeper:
    params:
      density: kde,flow,rnd
      seed: 0,1,2
