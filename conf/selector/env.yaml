# Pursue the environment's desired goal: the HER baseline. As in the reference code it gets neither the
# cutoff (there are no candidates to remove) nor go-explore; selector.go_explore=true turns go-explore on.
defaults:
  - schema_env
  - _self_

name: env
