# torchrl-mega: the paper's base agent (appendix C) with a goal-selection strategy.
# Group defaults: agent=ddpg, selector=env (HER), density=kde, logger=csv, env=fetch_reach (a short CPU run).
# Envs come last: each env file sets its per-task values (gamma, optimize_every, relabel, budget, ...).
defaults:
  - _self_
  - agent: ddpg
  - selector: env
  - density: kde
  - logger: csv
  - env: fetch_reach
  - ablation: none   # appendix D.4: ablation=no_rfaab|no_cutoff|no_go_explore (after env: it wins over it)

seed: 0
device: cpu            # cuda: networks, optimisation and relabeling on the GPU (simulators stay on the CPU)
torch_threads: null    # set e.g. 1 when several runs share a machine
# rfaab_R_F_A_A_B ratios (Real, Future, Actual, Achieved, Behavioural), future_K (= rfaab_1_K_0_0_0) or real.
# A value, not a group, so that any of the 324 names of the appendix's random search can be given.
relabel: rfaab_1_4_3_1_1
resume: null           # a run directory to continue from its last checkpoint

train:
  total_steps: 2_500_000     # environment steps, counted across parallel envs
  num_envs: 4                # training envs, stepped in a SerialEnv (train.parallel=true: ParallelEnv)
  parallel: false
  steps_per_batch: 1         # env steps per env per collector batch
  optimize_every: 1          # one optimisation step every n env steps (all envs counted)
  batch_size: 2000
  min_buffer: 2500           # no optimisation before this many stored transitions
  random_steps: 5000         # policy warm-up: uniform random actions
  relabel_warmup_steps: 25000  # future-only relabeling until then
  mep: false                 # MEP baseline: sample trajectories by entropy-based priority (appendix C)
  buffer_size: null          # null: the whole run fits (the paper's buffer is unbounded)
  replay_on_device: false    # keep the replay storage on `device`
  # What the replay stores per transition ("next.x" is ("next", "x")): what the losses, rfaab relabeling, the
  # selectors and the metrics read. The transforms' per-step bookkeeping (go-explore counts, success flags,
  # collector ids) stays out, so every replay sample gathers fewer fields. null: store everything.
  replay_keys: [observation, desired_goal, achieved_goal, env_goal, action,
                next.observation, next.desired_goal, next.achieved_goal, next.reward, next.done, next.terminated]
  eval_every: 5000
  eval_episodes: 30
  eval_envs: 10
  log_every: 5000
  checkpoint_every: 100000
  checkpoint_replay: true    # include the replay buffer in checkpoints (needed to resume exactly)
  progress: true             # tqdm bar
  timing: false              # log each phase's share of the wall time (time_share_env, _optimisation, ...)
  objective: test_success    # what train.py returns to sweepers: test_success, best_ or mean_test_success
