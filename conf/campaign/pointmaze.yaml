# Every PointMaze claim of the paper at CPU scale (+experiment=cpu_pointmaze_solve: 2 x 256 networks,
# batch 512 every 2 env steps, 1M env steps: about 3 hours of one core per run on a fast CPU, 7 (alone) to 23
# (shared) on a slow one, docs/RESULTS.md "agent.compile=true"; a run that meets the success rule stops early):
#   python -m torchrl_mega.campaign pointmaze           # run (again: resumes, skips what is finished)
#   python -m torchrl_mega.campaign pointmaze status    # every run's state
#   python -m torchrl_mega.campaign pointmaze plot      # the figures, from results/pointmaze alone
# A run ends at its budget or at the paper's success rule (test success >= 0.9 on three consecutive
# evaluations, train.stop_at_success). Runs go in this order: every method's seed 0, then seeds 1 and 2 of
# every method, methods in the order listed.
name: pointmaze
experiment: cpu_pointmaze_solve
overrides:
  - train.stop_at_success=true
  - train.checkpoint_every=50000   # what a killed run can lose
  - train.progress=false
  - torch_threads=1
  - agent.compile=true   # the faster end to end on this preset (docs/RESULTS.md, agent.compile=true)
seeds: [[0], [1, 2]]
methods:
  # 1. the baseline every other run is compared with, then OMEGA and HER on the same code
  - {name: mega, label: MEGA, overrides: [selector=mega]}
  - {name: omega, label: OMEGA, overrides: [selector=omega]}
  - {name: her, label: HER, overrides: [selector=env]}
  # 2. Figure 12 (appendix D.4): MEGA without each implementation feature
  - {name: mega_future4, label: MEGA with future_4 relabeling, overrides: [selector=mega, ablation=no_rfaab]}
  - {name: mega_no_cutoff, label: MEGA without the Q cutoff, overrides: [selector=mega, ablation=no_cutoff]}
  - {name: mega_no_go_explore, label: MEGA without go-explore, overrides: [selector=mega, ablation=no_go_explore]}
  # 3. Figure 8: MEGA with the other density models
  - {name: mega_flow, label: MEGA with a RealNVP flow, overrides: [selector=mega, density=flow]}
  - {name: mega_rnd, label: MEGA with RND, overrides: [selector=mega, density=rnd]}
  # 4. Figure 3's baselines (MEP: HER with MEP's entropy-prioritised replay, as the paper)
  - {name: diverse, label: Diverse, overrides: [selector=diverse]}
  - {name: achieved, label: Achieved, overrides: [selector=achieved]}
  - {name: minq, label: MinQ, overrides: [selector=minq]}
  - {name: goaldisc, label: GoalDisc, overrides: [selector=goaldisc]}
  - {name: mep, label: MEP, overrides: [selector=env, train.mep=true]}
  # 5. Figure 11 (appendix D.3): MEGA's and OMEGA's candidates scored by the learned entropy gain instead of
  # the minimum density
  - {name: entropy_gain, label: MEGA with learned entropy gain, overrides: [selector=entropy_gain]}
  - {name: omega_entropy_gain, label: OMEGA with learned entropy gain, overrides: [selector=omega_entropy_gain]}
figures:
  - name: figure3_pointmaze
    title: "PointMaze (Figure 3): test success"
    methods: [mega, omega, her, diverse, achieved, minq, goaldisc, mep]
    metrics: [test_success]
  - name: figure12_ablations
    title: "PointMaze ablations (Figure 12)"
    methods: [mega, mega_future4, mega_no_cutoff, mega_no_go_explore]
    metrics: [test_success]
  - name: figure8_density
    title: "PointMaze density models (Figure 8)"
    methods: [mega, mega_flow, mega_rnd]
    metrics: [test_success]
  - name: figure9_intrinsic_success
    title: "PointMaze intrinsic success (Figure 9)"
    methods: [mega, omega, diverse, achieved, minq, goaldisc]
    metrics: [intrinsic_success]
  - name: figure11_entropy_gain
    title: "PointMaze: minimum density vs learned entropy gain (Figure 11)"
    methods: [mega, entropy_gain, omega, omega_entropy_gain]
    metrics: [test_success, ag_entropy, omega_alpha]
  - name: figure11_wall_clock
    title: "PointMaze: minimum density vs learned entropy gain, against wall-clock time (Figure 11)"
    methods: [mega, entropy_gain, omega, omega_entropy_gain]
    metrics: [test_success]
    x: wall_clock
  - name: cells_reached
    title: "PointMaze: maze cells reached by the achieved goals"
    methods: [mega, omega, her, mega_future4, mega_no_cutoff, mega_no_go_explore, mega_flow, mega_rnd,
              diverse, achieved, minq, goaldisc, mep, entropy_gain, omega_entropy_gain]
    metrics: [cells_reached]
