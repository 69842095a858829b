# Kernel density estimate on z-scored goals (appendix C, the paper's choice), refitted at every optimisation
# step on 10,000 stored achieved goals drawn with replacement. Settings: KDEConfig in torchrl_mega/config.py.
defaults:
  - schema_kde
  - _self_

name: kde
