# @package _global_
# Appendix D.2 / Figure 2, increasing horizon: FetchPickAndPlace whose desired goals are uniform over a height
# range above the table; HER against OMEGA, 3 seeds per range (settings as paper_fetch_pick_and_place_hard).
#   python train.py -m +experiment=paper_fetch_height device=cuda
# The appendix names the ranges only in Figure 2's legend, which is not in our copy: the three ranges below
# (thirds of the hard task's 0-45 cm) are our choice; give others with
#   'env.kwargs.height_range=[0.0,0.1],[0.2,0.45]'
defaults:
  - override /env: fetch_pick_and_place_height

hydra:
  sweeper:
    params:
      selector: env,omega
      env.kwargs.height_range: "[0.0,0.15],[0.15,0.3],[0.3,0.45]"
      seed: 0,1,2
