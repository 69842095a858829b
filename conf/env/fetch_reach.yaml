# @package _global_
# FetchReach-v4 (gymnasium-robotics), sized for a laptop CPU: the default `python train.py` job.
# 256x2 networks, batch 256 and a short warm-up make it learn in 10k env steps (docs/RESULTS.md).
defaults:
  - /base/fetch
  - _self_

env:
  name: fetch_reach
  id: FetchReach-v4
relabel: future_4
torch_threads: 1
agent:
  hidden: [256, 256]
train:
  total_steps: 10000
  num_envs: 2
  optimize_every: 1
  batch_size: 256
  min_buffer: 1000
  random_steps: 1000
  relabel_warmup_steps: 0
  eval_every: 2000
  eval_envs: 10
  log_every: 1000
  checkpoint_every: 5000
