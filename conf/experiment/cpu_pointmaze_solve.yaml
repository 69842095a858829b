# @package _global_
# The headline at CPU scale (issue: MEGA solves PointMaze, HER does not): the paper's PointMaze with a
# larger learning budget than cpu_pointmaze, sized so that one run of 1M env steps fits a few hours of one
# core: 2 x 256 networks, batch 512 every 2 env steps (256 sampled transitions per env step, twice
# cpu_pointmaze's, an eighth of the paper's 2,000), 4 envs; relabeling, warm-ups, cutoff and go-explore as the
# paper. Every cadence counted in optimisation calls (the KDE refit every call, OMEGA's alpha, the Polyak
# update every 40 calls) keeps its number of calls, so per env step it comes half as often as in the paper.
# Evaluation every 10k steps (30 episodes).
#   python train.py -m +experiment=cpu_pointmaze_solve selector=env,mega seed=0,1,2 train.progress=false \
#       hydra/launcher=joblib hydra.launcher.n_jobs=2
# Measured speed and results: docs/RESULTS.md ("PointMaze: MEGA vs HER to 1M steps").
defaults:
  - cpu_pointmaze
  - _self_

agent:
  hidden: [256, 256]
train:
  total_steps: 1_000_000
  batch_size: 512
  optimize_every: 2
  eval_every: 10_000
  checkpoint_every: 100_000
