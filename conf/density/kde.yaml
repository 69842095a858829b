# Kernel density estimate on z-scored goals (appendix C, the paper's choice), refitted at every optimisation
# step on 10,000 stored achieved goals drawn with replacement.
name: kde
kernel: gaussian       # or exponential
bandwidth: 0.1         # in the z-scored space (scikit-learn's default of 1.0 is not the paper's)
fit_every: 1           # optimisation steps between refits
fit_samples: 10000     # stored achieved goals per refit
entropy_every: 250     # fits between achieved-goal entropy estimates (logged as ag_entropy)
entropy_samples: 500
