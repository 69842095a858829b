# RealNVP normalising flow (appendix C, zuko): one Adam step on 1,000 stored achieved goals every 2
# optimisation steps. Settings: FlowConfig in torchrl_mega/config.py.
defaults:
  - schema_flow
  - _self_

name: flow
