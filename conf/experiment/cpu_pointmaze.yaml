# @package _global_
# PointMaze sized for a 2-core CPU (about 20 minutes per run): `python train.py +experiment=cpu_pointmaze
# selector=mega` (it selects env=pointmaze). Smaller networks and batch, one optimisation step every 2 env
# steps, 150k env steps; relabeling, warm-ups, cutoff, go-explore and evaluation as the paper. Every cadence
# counted in optimisation calls (KDE refit, OMEGA's alpha, the Polyak update every 40) keeps its number of
# calls, so per env step it comes half as often as in the paper.
# What it can show: whether a selector spreads achieved goals over the maze (coverage of the 100 cells).
# What it cannot: the paper's test success curves, which need its 2.5M steps and 3 x 512 / batch 2000 agent.
defaults:
  - override /env: pointmaze

agent:
  hidden: [128, 128]
train:
  total_steps: 150_000
  num_envs: 4
  optimize_every: 2
  batch_size: 256
  eval_every: 25_000
  log_every: 5_000
  checkpoint_every: 50_000
torch_threads: 1
