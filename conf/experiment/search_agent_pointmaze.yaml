# @package _global_
# The appendix's second random search ("Hyperparameter Selection"): agent hyperparameters of a MEGA agent on
# PointMaze, one seed per configuration, 96 distinct configurations. The appendix counts its space as 960
# configurations and samples 96 (10%); the seven dimensions it lists below multiply to 2,880 (960 without the
# warm-up dimension). We search all seven as listed, drawing the appendix's 96:
#   epsilon {0, 0.1, 0.2, 0.3} x algorithm {DDPG, TD3} x batch {1000, 2000, 4000} x optimize every
#   {1, 2, 4, 8} x go-explore {0, 0.02, 0.05, 0.1, 0.2} x action noise {0.1, 0.2} x warm-up {2500, 5000, 10000}
# (drop train.random_steps from params for the 960-configuration space). Needs the sweeps extra and, at the
# paper's settings, a GPU:
#   python train.py -m +experiment=search_agent_pointmaze device=cuda
# Sampling, objective and results as in search_rfaab_pointmaze.yaml.
defaults:
  - override /env: pointmaze
  - override /selector: mega
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: grid

train:
  objective: mean_test_success

hydra:
  sweeper:
    direction: maximize
    study_name: search_agent_pointmaze
    n_trials: 96
    n_jobs: 1
    params:
      agent.epsilon: choice(0.0, 0.1, 0.2, 0.3)
      agent: choice(ddpg, td3)
      train.batch_size: choice(1000, 2000, 4000)
      train.optimize_every: choice(1, 2, 4, 8)
      env.go_explore: choice(0.0, 0.02, 0.05, 0.1, 0.2)
      agent.action_noise: choice(0.1, 0.2)
      train.random_steps: choice(2500, 5000, 10000)
