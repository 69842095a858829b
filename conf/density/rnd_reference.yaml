# RND as the paper's reference code runs it (the appendix's version is density=rnd): target and predictor
# with one hidden layer of 256 ReLU units and 256 outputs, on raw (not z-scored) goals, every Linear layer
# initialised orthogonally with zero bias; one SGD step (lr 0.1, weight decay 1e-5) on 256 stored achieved
# goals every optimisation step. Settings: RNDConfig.
defaults:
  - schema_rnd
  - _self_

name: rnd
hidden_features: [256]
out_features: 256
activation: relu
normalize: false
init: orthogonal
