defaults:
  - schema_logger
  - _self_

backend: csv   # one CSV per scalar under <run dir>/logs/scalars/
