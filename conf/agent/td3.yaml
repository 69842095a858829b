# TD3 (Fujimoto et al., 2018) on the same base: policy delay 2, target smoothing, doubled target interval.
# Settings: TD3Config in torchrl_mega/config.py.
defaults:
  - schema_td3
  - _self_

name: td3
