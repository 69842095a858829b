# @package _global_
# The paper's PointMaze experiment (Figure 3, 5 seeds): env=pointmaze at the paper's settings (3 x 512
# networks, batch 2000, one optimisation step per env step, rfaab_1_4_3_1_1, 2.5M env steps). Needs a GPU:
#   python train.py -m +experiment=paper_pointmaze device=cuda                     # every selector x 5 seeds
#   python train.py +experiment=paper_pointmaze selector=mega seed=0 device=cuda   # one run
# The MEP baseline is selector=env train.mep=true.
defaults:
  - override /env: pointmaze

hydra:
  sweeper:
    params:  # used by -m only; a command-line value of the same key replaces these
      selector: env,mega,omega,diverse,achieved,minq,goaldisc
      seed: 0,1,2,3,4
