# @package _global_
# FetchPush-v4 with HER (future_4) sized for one CPU core, with Plappert et al.'s exploration (Gaussian 0.2,
# epsilon-random 0.3) and networks (3 x 256; ours keep the paper's LayerNorm + GELU), batch 256, one
# optimisation step every 2 env steps over 2 envs, 250k env steps (about 70 minutes on a quiet core):
#   python train.py +experiment=cpu_fetch_push
# What it can show: whether the base agent learns a contact-rich Fetch task. docs/RESULTS.md has its curve.
defaults:
  - override /env: fetch_push

relabel: future_4
agent:
  hidden: [256, 256, 256]
  action_noise: 0.2
  epsilon: 0.3
  norm_std_min: 0.01  # Plappert et al.'s std floor: FetchPush's goal height never varies
train:
  total_steps: 250_000
  num_envs: 2
  optimize_every: 2
  batch_size: 256
  eval_every: 10_000
  log_every: 5_000
  checkpoint_every: 50_000
torch_threads: 1
