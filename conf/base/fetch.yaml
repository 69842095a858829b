# @package _global_
# What the paper's Fetch tasks share (appendix C): 50 steps, never done (no terminal in the Bellman target),
# test success = success of the final step, rfaab_1_5_2_1_1, gamma 0.98, one optimisation step every 4 env
# steps. EnvConfig (torchrl_mega/config.py) has the other env defaults. Each conf/env/fetch_*.yaml lists this
# file first and sets its own id and budget.
env:
  max_episode_steps: 50
  terminate_on_success: false
  eval_success: final
relabel: rfaab_1_5_2_1_1
agent:
  gamma: 0.98
train:
  optimize_every: 4
