# Entropy gain with a learned conditional q(g'|g) (appendix D.3): the valid candidate of largest expected
# discrete entropy gain (Eq. 9). Three times MEGA's wall-clock time in the paper.
name: entropy_gain
cutoff: true           # Q cutoff on candidates (appendix C; ablation D.4: selector.cutoff=false)
go_explore: true       # extra epsilon env.go_explore per step the goal was reached (ablation: false)
num_candidates: 100    # N achieved goals drawn per resetting env
cutoff_start: -3.0     # initial and highest cutoff
cutoff_window: 10      # sliding window of finished training episodes (cleared when the cutoff moves)
cutoff_lower_at: 0.7   # intrinsic success >= this lowers the cutoff by cutoff_step ...
cutoff_raise_at: 0.3   # ... <= this raises it
cutoff_step: 1.0
num_achieved: 10             # K potential achieved goals per candidate (one is the candidate itself)
conditional_fit_every: null  # optimisation steps between refits of the two KDEs (null: env.max_episode_steps)
conditional_samples: 10000   # (behavioural, achieved) pairs per refit
kernel: null                 # null: the density's (KDE) kernel, else gaussian
bandwidth: null              # null: the density's (KDE) bandwidth, else 0.1
