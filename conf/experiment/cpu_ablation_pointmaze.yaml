# @package _global_
# CPU-sized appendix D.4 ablation on PointMaze: paper_ablation_pointmaze's four variants x 3 seeds with
# cpu_pointmaze's agent and budget (about 20 minutes per run on a quiet core, 12 runs):
#   python train.py -m +experiment=cpu_ablation_pointmaze hydra/launcher=joblib hydra.launcher.n_jobs=2
# What it can show: each feature's effect on exploration (cells of the maze reached, achieved-goal entropy,
# intrinsic success). What it cannot: the effect on test success, which at this budget is 0 for every variant.
defaults:
  - paper_ablation_pointmaze
  - cpu_pointmaze
  - _self_
