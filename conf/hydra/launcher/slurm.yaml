# @package hydra.launcher
# SLURM through submitit (pip install -e ".[sweeps]"): one job array per sweep, one GPU per run, e.g.
#   python train.py -m hydra/launcher=slurm hydra.launcher.partition=gpu device=cuda \
#       env=pointmaze,antmaze selector=env,mega,omega seed=0,1,2,3,4
# Every run writes its logs, config and checkpoints into its own directory of the sweep
# (multirun/<date>/<time>/<job number>/); resume one with resume=<that directory>.
# Any field of submitit's SlurmQueueConf can be set the same way (hydra.launcher.<field>=...).
defaults:
  - submitit_slurm

partition: null          # your cluster's partition (null: the cluster's default)
gpus_per_node: 1
cpus_per_task: 8         # the envs run on the CPU: give each run a few cores
tasks_per_node: 1
nodes: 1
mem_gb: 32
timeout_min: 4320        # 3 days: the paper's longest runs (10M env steps) need about that on one GPU
array_parallelism: 64    # runs of the sweep at once
setup: []                # shell lines before each run, e.g. ["source .venv/bin/activate"]
