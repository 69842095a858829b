# The central PointMaze claim and Figures 12 and 8 at CPU scale (+experiment=cpu_pointmaze_solve: 2 x 256
# networks, batch 512 every 2 env steps). Every run ends at 750,000 env steps or at this project's success rule
# (test success >= 0.9 on three consecutive evaluations, train.stop_at_success; neither the paper nor the
# reference stops early), whichever comes first: every MEGA and OMEGA seed so far met the rule by 690k. A run
# costs 2.7 h of one core at 13 ms per env step (a fast 2-core VM) to ~5.4 h on a slow one (docs/RESULTS.md).
#   python -m torchrl_mega.campaign pointmaze           # run (again: resumes, skips what is finished)
#   python -m torchrl_mega.campaign pointmaze status    # every run's state
#   python -m torchrl_mega.campaign pointmaze plot      # the figures, from results/pointmaze alone
# Runs go in this order: every method's seed 0 (methods in the order listed), then seed 1, then seed 2;
# the methods of priority 1 (Figure 3's baselines, Figure 11) after every seed of those of priority 0.
# The exploration claims (Figure 9, cells reached, the baselines) are conf/campaign/pointmaze_explore.yaml.
name: pointmaze
experiment: cpu_pointmaze_solve
overrides:
  - train.stop_at_success=true
  - train.total_steps=750000
  - train.checkpoint_every=50000   # what a killed run can lose
  - train.progress=false
  - torch_threads=1
  - agent.compile=true   # the faster end to end on this preset (docs/RESULTS.md, agent.compile=true)
seeds: [[0], [1], [2]]
methods:
  # 1. the central claim: MEGA, then HER and OMEGA on the same code
  - {name: mega, label: MEGA, overrides: [selector=mega]}
  - {name: her, label: HER, overrides: [selector=env]}
  - {name: omega, label: OMEGA, overrides: [selector=omega]}
  # 2. Figure 12 (appendix D.4): MEGA without each implementation feature
  - {name: mega_no_go_explore, label: MEGA without go-explore, overrides: [selector=mega, ablation=no_go_explore]}
  - {name: mega_no_cutoff, label: MEGA without the Q cutoff, overrides: [selector=mega, ablation=no_cutoff]}
  - {name: mega_future4, label: MEGA with future_4 relabeling, overrides: [selector=mega, ablation=no_rfaab]}
  # 3. Figure 8: MEGA with the other density models
  - {name: mega_rnd, label: MEGA with RND, overrides: [selector=mega, density=rnd]}
  - {name: mega_flow, label: MEGA with a RealNVP flow, overrides: [selector=mega, density=flow]}
  # 4. Figure 3's baselines (MEP: HER with MEP's entropy-prioritised replay, as the paper)
  - {name: diverse, label: Diverse, overrides: [selector=diverse], priority: 1}
  - {name: achieved, label: Achieved, overrides: [selector=achieved], priority: 1}
  - {name: minq, label: MinQ, overrides: [selector=minq], priority: 1}
  - {name: goaldisc, label: GoalDisc, overrides: [selector=goaldisc], priority: 1}
  - {name: mep, label: MEP, overrides: [selector=env, train.mep=true], priority: 1}
  # 5. Figure 11 (appendix D.3): MEGA's and OMEGA's candidates scored by the learned entropy gain instead of
  # the minimum density
  - {name: entropy_gain, label: MEGA with learned entropy gain, overrides: [selector=entropy_gain], priority: 1}
  - {name: omega_entropy_gain, label: OMEGA with learned entropy gain, overrides: [selector=omega_entropy_gain],
     priority: 1}
figures:
  - name: figure3_pointmaze
    title: "PointMaze (Figure 3): test success, 750k env steps"
    methods: [mega, omega, her, diverse, achieved, minq, goaldisc, mep]
    metrics: [test_success]
  - name: central_pointmaze
    title: "PointMaze (Figure 3, MEGA / OMEGA / HER): test success, 750k env steps"
    methods: [mega, omega, her]
    metrics: [test_success]
  - name: figure12_ablations
    title: "PointMaze ablations (Figure 12)"
    methods: [mega, mega_future4, mega_no_cutoff, mega_no_go_explore]
    metrics: [test_success]
  - name: figure8_density
    title: "PointMaze density models (Figure 8)"
    methods: [mega, mega_flow, mega_rnd]
    metrics: [test_success]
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
    metrics: [cells_reached, cell_entropy]
