# @package _global_
# CPU-sized Figure 3 on PointMaze: HER (selector=env) against MEGA, OMEGA, Diverse and Achieved, 3 seeds
# each, with cpu_pointmaze's agent and budget (about 20 minutes per run on a quiet core, 15 runs):
#   python train.py -m +experiment=cpu_selectors_pointmaze hydra/launcher=joblib hydra.launcher.n_jobs=2
# The study in docs/RESULTS.md was run this way (one run per command). What it can show: which selectors
# spread the achieved goals over the maze. What it cannot: test success (0 for every selector at 150k steps).
defaults:
  - cpu_pointmaze
  - _self_

hydra:
  sweeper:
    params:
      selector: env,mega,omega,diverse,achieved
      seed: 0,1,2
