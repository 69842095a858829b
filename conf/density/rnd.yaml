# Random network distillation (appendix C): a pseudo-density (negative prediction error); one SGD step on
# 256 stored achieved goals every optimisation step. It only ranks goals (ag_entropy is a mean error).
name: rnd
hidden_features: [256, 256]   # GELU MLPs of target and predictor
out_features: 128             # embedding size (not given by the paper)
lr: 0.1
weight_decay: 0.00001
fit_every: 1
fit_samples: 256
entropy_every: 250
entropy_samples: 500
