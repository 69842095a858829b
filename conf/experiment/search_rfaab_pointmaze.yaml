# @package _global_
# The appendix's first random search ("Hyperparameter Selection"): the rfaab ratios of a MEGA agent on
# PointMaze, one seed per configuration, 32 distinct configurations (~10%) of the 324-configuration grid
#   real in {0,1,2} x future in {3,4,5,6} x actual in {1,2,3} x achieved in {1,2,3} x behavioural in {0,1,2}.
# Needs the sweeps extra (pip install -e ".[sweeps]") and, at the paper's settings, a GPU:
#   python train.py -m +experiment=search_rfaab_pointmaze device=cuda
#   python train.py -m +experiment=[search_rfaab_pointmaze,cpu_pointmaze] hydra/launcher=joblib   # CPU-sized
# Optuna's GridSampler draws unvisited grid points at random, so the 32 trials are distinct; optuna 2.10 does
# not seed that draw. Each trial returns train.objective (mean test success over the run's evaluations: the
# area under its learning curve, i.e. "converged fastest"); the sweep directory's optimization_results.yaml
# names the best configuration. hydra.sweeper.n_jobs trials are launched at a time (with the joblib or slurm
# launcher, in parallel).
defaults:
  - override /env: pointmaze
  - override /selector: mega
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: grid

search:  # the five proportions the sweeper sets; relabel is assembled from them
  real: 1
  future: 4
  actual: 3
  achieved: 1
  behavioural: 1
relabel: rfaab_${search.real}_${search.future}_${search.actual}_${search.achieved}_${search.behavioural}
train:
  objective: mean_test_success

hydra:
  sweeper:
    direction: maximize
    study_name: search_rfaab_pointmaze
    n_trials: 32
    n_jobs: 1
    params:
      search.real: choice(0, 1, 2)
      search.future: choice(3, 4, 5, 6)
      search.actual: choice(1, 2, 3)
      search.achieved: choice(1, 2, 3)
      search.behavioural: choice(0, 1, 2)
