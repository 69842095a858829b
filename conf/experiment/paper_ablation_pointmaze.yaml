# @package _global_
# Appendix D.4 / Figure 12 (left): MEGA on PointMaze with all features, and without each of rfaab (future_4
# instead), the Q cutoff, go-explore; 3 seeds, the paper's PointMaze settings. Needs a GPU:
#   python train.py -m +experiment=paper_ablation_pointmaze device=cuda
#   python train.py +experiment=paper_ablation_pointmaze ablation=no_cutoff device=cuda   # one variant
defaults:
  - override /env: pointmaze
  - override /selector: mega

hydra:
  sweeper:
    params:
      ablation: none,no_rfaab,no_cutoff,no_go_explore
      seed: 0,1,2
