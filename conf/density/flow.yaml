# RealNVP normalising flow (appendix C): one Adam step on 1,000 stored achieved goals every 2 optimisation
# steps.
name: flow
num_transforms: 6             # 3 pairs of alternating affine couplings
hidden_features: [256, 256]   # leaky-ReLU MLP of each coupling
lr: 0.001
fit_every: 2
fit_samples: 1000
entropy_every: 250
entropy_samples: 500
