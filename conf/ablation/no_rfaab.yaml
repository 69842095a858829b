# @package _global_
# Appendix D.4 ablation (1): HER's future_4 relabeling instead of rfaab.
relabel: future_4
