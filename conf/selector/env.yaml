# Pursue the environment's desired goal: the HER baseline.
name: env
