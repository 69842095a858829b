# @package _global_
# Appendix D.3 / Figure 11: minimum density against the learned-conditional estimate of the entropy gain (Eq. 9)
# for choosing behavioural goals on PointMaze, in MEGA and in OMEGA; 3 seeds. Needs a GPU:
#   python train.py -m +experiment=paper_entropy_gain_pointmaze device=cuda
defaults:
  - override /env: pointmaze

hydra:
  sweeper:
    params:
      selector: mega,entropy_gain,omega,omega_entropy_gain
      seed: 0,1,2
