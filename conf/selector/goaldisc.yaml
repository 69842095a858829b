# GoalDisc baseline (GoalGAN's GOID criterion): the candidate with D(s0, g) closest to 0.5. No cutoff.
name: goaldisc
cutoff: false          # the paper uses none with GoalDisc
go_explore: true       # extra epsilon env.go_explore per step the goal was reached (ablation: false)
num_candidates: 100    # N achieved goals drawn per resetting env
cutoff_start: -3.0     # initial and highest cutoff
cutoff_window: 10      # sliding window of finished training episodes (cleared when the cutoff moves)
cutoff_lower_at: 0.7   # intrinsic success >= this lowers the cutoff by cutoff_step ...
cutoff_raise_at: 0.3   # ... <= this raises it
cutoff_step: 1.0
train_every: 250       # optimisation steps between discriminator trainings (from the first step)
batch_size: 100        # episodes per training batch (training waits for more), drawn with replacement ...
history: 200           # ... from the ring of this many most recent training episodes
train_steps: 1         # Adam steps per training
lr: 0.001
# The discriminator has the critic's architecture (null when loaded without the full config: 3 x 512 with
# LayerNorm, the paper's critic).
hidden: ${oc.select:agent.hidden,null}
layer_norm: ${oc.select:agent.layer_norm,null}
