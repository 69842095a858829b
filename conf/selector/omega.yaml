# OMEGA (Algorithm 2): the env's goal with probability alpha = 1 / max(bias + KL(p_dg || p_ag), 1)
# (if its Q passes the cutoff), else MEGA.
name: omega
cutoff: true           # Q cutoff on candidates (appendix C; ablation D.4: selector.cutoff=false)
go_explore: true       # extra epsilon env.go_explore per step the goal was reached (ablation: false)
num_candidates: 100    # N achieved goals drawn per resetting env
cutoff_start: -3.0     # initial and highest cutoff
cutoff_window: 10      # sliding window of finished training episodes (cleared when the cutoff moves)
cutoff_lower_at: 0.7   # intrinsic success >= this lowers the cutoff by cutoff_step ...
cutoff_raise_at: 0.3   # ... <= this raises it
cutoff_step: 1.0
bias: -3.0             # b, the same for every environment
kl_every: 100          # optimisation steps between refits of the desired-goal KDE (and alpha)
kl_samples: 1000       # past desired goals per refit / Monte Carlo KL estimate
