# @package _global_
# Appendix D.4 / Figure 12 (right): MEGA on FetchStack2 with all features and without each of rfaab, the Q
# cutoff, go-explore; 3 seeds. Uses the appendix's more stable FetchStack2 agent: action l2 1e-2, target
# networks updated every 10 optimisation steps, no gradient clipping. Needs a GPU:
#   python train.py -m +experiment=paper_ablation_fetch_stack2 device=cuda
defaults:
  - override /env: fetch_stack2
  - override /selector: mega

agent:
  action_l2: 0.01
  target_update_every: 10
  grad_clip: null

hydra:
  sweeper:
    params:
      ablation: none,no_rfaab,no_cutoff,no_go_explore
      seed: 0,1,2
