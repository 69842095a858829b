# OMEGA with entropy-gain picks (appendix D.3, Figure 11): the env's goal with probability
# alpha = 1 / max(bias + KL(p_dg || p_ag), 1) (if its Q passes the cutoff), else the valid candidate of largest
# expected entropy gain under the learned q(g'|g). Settings (OMEGA's bias, kl_every, kl_samples and entropy
# gain's; kernel / bandwidth are the conditional KDEs'): OMEGAEntropyGainConfig in torchrl_mega/config.py.
defaults:
  - schema_omega_entropy_gain
  - _self_

name: omega_entropy_gain
