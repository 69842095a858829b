# The exploration claims at CPU scale (appendix C, Figure 9): does MEGA spread its achieved goals over the
# maze faster than the baselines? +experiment=cpu_pointmaze (2 x 128 networks, batch 256 every 2 env steps)
# to a fixed 150k env steps (no early stop: every method gets the same budget), seeds 0, 1, 2.
#   python -m torchrl_mega.campaign pointmaze_explore           # run (again: resumes, skips what is finished)
#   python -m torchrl_mega.campaign pointmaze_explore status    # every run's state
#   python -m torchrl_mega.campaign pointmaze_explore plot      # the figures, from results/pointmaze_explore
# Runs go in this order: every method's seed 0, then seed 1 of every method, then seed 2.
name: pointmaze_explore
experiment: cpu_pointmaze
overrides:
  - train.progress=false
  - torch_threads=1
seeds: [[0], [1], [2]]
methods:
  - {name: mega, label: MEGA, overrides: [selector=mega]}
  - {name: omega, label: OMEGA, overrides: [selector=omega]}
  - {name: her, label: HER, overrides: [selector=env]}
  - {name: diverse, label: Diverse, overrides: [selector=diverse]}
  - {name: achieved, label: Achieved, overrides: [selector=achieved]}
  - {name: minq, label: MinQ, overrides: [selector=minq]}
  - {name: goaldisc, label: GoalDisc, overrides: [selector=goaldisc]}
  - {name: mep, label: MEP, overrides: [selector=env, train.mep=true]}
  - {name: entropy_gain, label: MEGA with learned entropy gain, overrides: [selector=entropy_gain]}
figures:
  - name: explore_intrinsic_success
    title: "PointMaze intrinsic success (Figure 9), 150k env steps"
    methods: [mega, omega, diverse, achieved, minq, goaldisc, entropy_gain]
    metrics: [intrinsic_success]
  - name: explore_cells_reached
    title: "PointMaze: maze cells reached by the achieved goals (appendix C)"
    methods: [mega, omega, her, diverse, achieved, minq, goaldisc, mep, entropy_gain]
    metrics: [cells_reached, cell_entropy]
