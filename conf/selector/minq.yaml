# MinQ baseline: the valid candidate of lowest Q(s0, g, pi(s0, g)) (like DDLUS).
# Candidates, Q cutoff and go-explore: SelectorConfig in torchrl_mega/config.py (the paper's values).
defaults:
  - schema_minq
  - _self_

name: minq
