# @package _global_
# Appendix D.4 ablation (2): no Q-value cutoff on goal candidates.
selector:
  cutoff: false
