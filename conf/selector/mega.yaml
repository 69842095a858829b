# MEGA (Algorithm 2): the valid candidate of lowest achieved-goal density (conf/density).
# Candidates, Q cutoff and go-explore: SelectorConfig in torchrl_mega/config.py (the paper's values).
defaults:
  - schema_mega
  - _self_

name: mega
