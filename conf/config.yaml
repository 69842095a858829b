# torchrl-mega: the paper's base agent (appendix C) with a goal-selection strategy.
# Every setting, its default and its meaning live in one place, the schemas of torchrl_mega/config.py
# (base_config here, schema_<name> in each group): these files only say what differs. A misspelt key, here or
# on the command line, fails when Hydra composes the config.
# Group defaults: agent=ddpg, selector=env (HER), density=kde, logger=csv, env=fetch_reach (a short CPU run).
# Envs come last: each env file sets its per-task values (gamma, optimize_every, relabel, budget, ...).
defaults:
  - base_config
  - _self_
  - agent: ddpg
  - selector: env
  - density: kde
  - logger: csv
  - env: fetch_reach
  - ablation: none   # appendix D.4: ablation=no_rfaab|no_cutoff|no_go_explore (after env: it wins over it)
