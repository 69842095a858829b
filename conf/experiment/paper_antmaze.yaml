# @package _global_
# The paper's Antmaze experiment (Figure 3, 5 seeds): env=antmaze at the paper's settings (500-step episodes,
# gamma 0.99, optimise every 2 env steps, go-explore 0.01, 10M env steps). Needs a GPU:
#   python train.py -m +experiment=paper_antmaze device=cuda selector=env,mega,omega
defaults:
  - override /env: antmaze

hydra:
  sweeper:
    params:
      selector: env,mega,omega,diverse,achieved,minq,goaldisc
      seed: 0,1,2,3,4
