# @package _global_
# Appendix D.4 ablation (3): no extra epsilon exploration after reaching the behavioural goal.
selector:
  go_explore: false
