# DDPG with the tricks of Plappert et al. (2018), appendix C "Base Implementation" / "Optimization".
name: ddpg
hidden: [512, 512, 512]      # 3 x (Linear -> LayerNorm -> GELU)
layer_norm: true
gamma: 0.98
lr: 0.001                    # Adam, actor and critic
action_l2: 0.1               # on the unscaled actor output
grad_clip: 5.0               # gradient value clipping (null: none)
tau: 0.05                    # Polyak coefficient ...
target_update_every: 40      # ... applied every 40 optimisation steps
clip_target: true            # Bellman targets in [-1/(1-gamma), 0]
action_noise: 0.1            # Gaussian, in units of max_action
epsilon: 0.1                 # epsilon-random actions (go-explore adds to it per env)
policy_delay: 1
norm_eps: 1.0e-8             # normaliser: z-score with sqrt(var + norm_eps) ...
norm_std_min: 0.01           # ... floored at this std (Plappert et al.'s floor; the paper's code has none):
                             # without it a goal coordinate the env never varies (FetchPush's, FetchStack2's
                             # heights) is scaled by 1e4 and relabeled goals stop looking like real ones
