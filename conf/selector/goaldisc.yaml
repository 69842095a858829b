# GoalDisc baseline (GoalGAN's GOID criterion): the candidate with D(s0, g) closest to 0.5; no cutoff.
# Settings: GoalDiscConfig in torchrl_mega/config.py. The discriminator has the critic's architecture:
defaults:
  - schema_goaldisc
  - _self_

name: goaldisc
hidden: ${agent.hidden}
layer_norm: ${agent.layer_norm}
