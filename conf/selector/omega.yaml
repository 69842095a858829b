# OMEGA (Algorithm 2): the env's goal with probability alpha = 1 / max(bias + KL(p_dg || p_ag), 1)
# (if its Q passes the cutoff), else MEGA. Settings (bias, kl_every, kl_samples and MEGA's): OMEGAConfig in
# torchrl_mega/config.py.
defaults:
  - schema_omega
  - _self_

name: omega
