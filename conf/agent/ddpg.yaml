# DDPG with the tricks of Plappert et al. (2018), appendix C "Base Implementation" / "Optimization".
# Settings and the paper's values: DDPGConfig in torchrl_mega/config.py.
defaults:
  - schema_ddpg
  - _self_

name: ddpg
