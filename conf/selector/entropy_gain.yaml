# Entropy gain with a learned conditional q(g'|g) (appendix D.3): the valid candidate of largest expected
# discrete entropy gain (Eq. 9); three times MEGA's wall-clock time in the paper. Settings:
# EntropyGainConfig in torchrl_mega/config.py.
defaults:
  - schema_entropy_gain
  - _self_

name: entropy_gain
