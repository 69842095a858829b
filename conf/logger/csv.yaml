backend: csv   # one CSV per scalar under <run dir>/logs/scalars/
