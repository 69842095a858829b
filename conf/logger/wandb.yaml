defaults:
  - schema_logger
  - _self_

backend: wandb   # pip install '.[wandb]'
wandb_kwargs:
  project: torchrl-mega
  mode: online   # offline to log locally and sync later
