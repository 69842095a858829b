# Achieved baseline: a valid candidate drawn uniformly (RIG, DISCERN's naive strategy).
# Candidates, Q cutoff and go-explore: SelectorConfig in torchrl_mega/config.py (the paper's values).
defaults:
  - schema_achieved
  - _self_

name: achieved
