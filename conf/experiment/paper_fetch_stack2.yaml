# @package _global_
# The paper's FetchStack2 (Figure 3, 5 seeds): optimise every 10 env steps, rfaab_1_5_2_1_1, 10M env steps,
# the main experiments' agent (the more stable variant of appendix D.4 is paper_ablation_fetch_stack2).
# Needs a GPU:
#   python train.py +experiment=paper_fetch_stack2 selector=omega device=cuda
#   python train.py -m +experiment=paper_fetch_stack2 device=cuda            # every selector x 5 seeds
defaults:
  - override /env: fetch_stack2

hydra:
  sweeper:
    params:
      selector: env,mega,omega,diverse,achieved,minq,goaldisc
      seed: 0,1,2,3,4
