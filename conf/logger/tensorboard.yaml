defaults:
  - schema_logger
  - _self_

backend: tensorboard   # pip install '.[tensorboard]'
