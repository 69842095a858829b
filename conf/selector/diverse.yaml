# Diverse baseline: a valid candidate drawn with probability proportional to 1 / p_ag (Skew-Fit, DISCERN).
# Candidates, Q cutoff and go-explore: SelectorConfig in torchrl_mega/config.py (the paper's values).
defaults:
  - schema_diverse
  - _self_

name: diverse
