# TD3 (Fujimoto et al., 2018) on the same base: policy delay 2, target smoothing, doubled target interval.
defaults:
  - ddpg
  - _self_
name: td3
policy_delay: 2
policy_noise: 0.1            # target smoothing noise, units of max_action
noise_clip: 0.3
target_update_every: 80
