# Random network distillation (appendix C): a pseudo-density (negative prediction error); one SGD step on
# 256 stored achieved goals every optimisation step. It only ranks goals (ag_entropy is a mean error).
# Settings: RNDConfig in torchrl_mega/config.py.
defaults:
  - schema_rnd
  - _self_

name: rnd
