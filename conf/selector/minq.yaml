# MinQ baseline: the valid candidate of lowest Q(s0, g, pi(s0, g)) (like DDLUS).
name: minq
cutoff: true           # Q cutoff on candidates (appendix C; ablation D.4: selector.cutoff=false)
go_explore: true       # extra epsilon env.go_explore per step the goal was reached (ablation: false)
num_candidates: 100    # N achieved goals drawn per resetting env
cutoff_start: -3.0     # initial and highest cutoff
cutoff_window: 10      # sliding window of finished training episodes (cleared when the cutoff moves)
cutoff_lower_at: 0.7   # intrinsic success >= this lowers the cutoff by cutoff_step ...
cutoff_raise_at: 0.3   # ... <= this raises it
cutoff_step: 1.0
