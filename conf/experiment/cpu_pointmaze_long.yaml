# @package _global_
# cpu_pointmaze with the budget of "an hour or so of CPU" per run: 400k env steps (about 55 minutes on a quiet
# core), checkpoints every 100k. For the HER-vs-MEGA coverage study over 3 seeds:
#   python train.py -m +experiment=cpu_pointmaze_long selector=env,mega seed=0,1,2 hydra/launcher=joblib \
#       hydra.launcher.n_jobs=2
# What it can show and cannot: as cpu_pointmaze.
defaults:
  - cpu_pointmaze
  - _self_

train:
  total_steps: 400_000
  checkpoint_every: 100_000
