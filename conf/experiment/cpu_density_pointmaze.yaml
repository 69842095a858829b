# @package _global_
# CPU-sized Figure 8: MEGA on PointMaze with KDE, RealNVP flow and RND densities x 3 seeds, with
# cpu_pointmaze's agent and budget (about 20 to 40 minutes per run on a quiet core: the flow costs most):
#   python train.py -m +experiment=cpu_density_pointmaze hydra/launcher=joblib hydra.launcher.n_jobs=2
# What it can show: how far each density model drives exploration (cells reached, achieved-goal entropy).
# What it cannot: the paper's test success curves (0 at this budget).
defaults:
  - paper_density_pointmaze
  - cpu_pointmaze
  - _self_
