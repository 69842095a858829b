# @package _global_
# What the maze tasks share (appendix C): first-visit-success terminals (a relabeled transition that reaches its
# goal does not bootstrap; the episode itself goes on), evaluation success at any step (evaluation episodes run
# their full length, as the reference's), rfaab_1_4_3_1_1, one optimisation step every env step. EnvConfig
# (torchrl_mega/config.py) has the other env defaults. Each maze env file lists this file first and sets its
# own id, horizon, gamma and budget.
env:
  terminate_on_success: true
  eval_success: any
relabel: rfaab_1_4_3_1_1
train:
  optimize_every: 1
