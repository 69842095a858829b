# @package _global_
# The paper's FetchPickAndPlace (hard goals, 20-45 cm above the table; Figure 3, 5 seeds): optimise every 4 env
# steps, rfaab_1_5_2_1_1, 5M env steps. Needs a GPU:
#   python train.py -m +experiment=paper_fetch_pick_and_place_hard device=cuda selector=env,omega
defaults:
  - override /env: fetch_pick_and_place_hard

hydra:
  sweeper:
    params:
      selector: env,mega,omega,diverse,achieved,minq,goaldisc
      seed: 0,1,2,3,4
