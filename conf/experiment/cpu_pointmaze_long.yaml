# @package _global_
# cpu_pointmaze with a longer budget: 400k env steps (35 to 41 minutes of one core per run, measured on the
# 2-core development machine, docs/RESULTS.md), checkpoints every 100k. The HER-vs-MEGA study, 3 seeds:
#   python train.py -m +experiment=cpu_pointmaze_long selector=env,mega seed=0,1,2 hydra/launcher=joblib \
#       hydra.launcher.n_jobs=2
# What it can show and cannot: as cpu_pointmaze.
defaults:
  - cpu_pointmaze
  - _self_

train:
  total_steps: 400_000
  checkpoint_every: 100_000
