# @package _global_
# No ablation: every implementation feature of appendix D.4 as the selector and env configs set it.
