# single_uav: the paper's plant, one UAV.
# A 100 x 100 x 22 space (one cell = one unit), box buildings drawn anew each episode,
# one target, wind of 30 km/h that grows with height and gusts, a battery that can run out.
# Every key is described in README.md ("Scenario format"); units: cells, degrees, km/h, steps.
name: single_uav
description: The paper's power plant with one UAV, box buildings, wind and a battery.

world:
  bounds: [100, 100, 22]          # x, y, z extent of the flight volume (paper: 100 x 100 x 22)

obstacles:
  fixed: []                       # obstacles present in every episode (box, cylinder, capsule, sphere)
  random:                         # generators drawn each episode
    - kind: buildings
      count: [6, 12]              # how many, inclusive range (paper's code: randint(level, 2 level))
      footprint: [2, 20]          # side lengths range (paper's code: half-extents 1..10)
      height: [9, 13]             # heights range (paper's code: 9..13)
      region: {low: [10, 10], high: [90, 90]}   # where building centres may lie (x, y; paper's code)
      yaw: [0, 0]                 # rotation about z, degrees

uavs:
  count: 1                        # N
  radius: 0.4                     # collision sphere radius
  step: 1.0                       # cells per axis per step
  start: {low: [15, 10, 3], high: [30, 90, 7]}  # start region (paper's code)
  separation: 3.0                 # minimum distance between starts
  mutual_collisions: true         # UAVs crash into each other

targets:
  mode: common                    # common: every UAV flies to the same target; shared: the fleet covers them
  count: 1                        # K (common mode: 1)
  region: {low: [60, 10, 3], high: [90, 90, 15]}  # target region (paper's code)
  radius: 1.5                     # a UAV within this distance inspects the target
  clearance: 2.0                  # minimum distance from a target to any obstacle
  min_start_distance: 30.0        # minimum distance from every start

wind:
  speed_kmh: 30.0                 # base speed at reference_height (paper: 30 km/h)
  speed_jitter_kmh: 5.0           # std of the per-episode change of the base speed
  direction_deg: null             # direction the wind blows towards (from +x, ccw); null = random per episode
  reference_height: 10.0          # height of the base speed
  shear_exponent: 0.14            # power-law growth with height: (z / reference_height) ** exponent
  vertical_kmh: 0.0               # constant updraft (+) or downdraft (-)
  gusts: {sigma_kmh: 4.0, tau_steps: 20.0}   # Ornstein-Uhlenbeck gusts: std and correlation time
  drift_gain: 0.01                # cells of drift per step per km/h (30 km/h -> 0.3 cells/step)

battery:
  capacity: 250.0                 # energy units at start
  hover: 0.5                      # per step
  horizontal: 0.6                 # per cell flown horizontally
  climb: 1.2                      # per cell up
  descend: 0.2                    # per cell down
  headwind: 0.01                  # per km/h of wind against the motion, per cell flown
  wind_hover: 0.01                # per km/h of horizontal wind held against, per step

rewards:                          # the paper's Algorithm 2
  climb_weight: -0.07             # x |z - z_target| each step
  target_weight: 8.0              # x distance gained towards the target each step (default 2; README "Training")
  distance: octile                # shortest flight on the 26-move lattice (euclidean: the paper's straight line)
  proximity_scaling: false        # multiply the target term by d0 / d (the paper's code), capped
  proximity_cap: 5.0
  reach: 500.0
  crash: -500.0
  timeout: -30.0
  battery_empty: -30.0
  idle: -1.0                      # penalty for a step without a commanded move
  step: -1.0                      # a cost on every step (not in the paper): dithering behind a building costs
  energy: 0.0                     # a cost per unit of battery used (not in the paper)
  turn: -2.0                      # a cost per change of the commanded move (not in the paper; README)
  length: -2.0                    # a cost per cell of the commanded move (not in the paper): a diagonal costs its length
  team: false                     # true: every UAV gets the fleet's mean reward

episode:
  max_steps: 200

flight:                           # docs/guide/environment.md "Macro-moves"
  macro_cells: 8                  # a decision flies its move for up to 8 cells, each its own physics step
  stop_drift: true                # a move also stops where the wind's drift closes on an obstacle beside it

sensing:
  neighbors: 3                    # nearest other UAVs in each observation
  clearance_range: 8.0            # the clearance sensor saturates here
  neighbor_range: 20.0            # scale of neighbour offsets

curriculum:                       # each stage = this file + its overrides; the last stage is the file itself
  window: 100                     # episodes over which the success rate is measured
  stages:
    - name: open
      promote_at: 0.9             # success rate that promotes to the next stage (paper's code: 80%)
      overrides:
        obstacles: {random: []}
        wind: {speed_kmh: 10.0, gusts: {sigma_kmh: 1.0, tau_steps: 20.0}}
    - name: sparse
      promote_at: 0.9
      overrides:
        obstacles: {random: [{kind: buildings, count: [3, 6], footprint: [2, 14], height: [9, 13], region: {low: [10, 10], high: [90, 90]}}]}
        wind: {speed_kmh: 20.0}
    - name: plant
      promote_at: 1.0
      overrides: {}

training:                         # settings for `fleet train` (README "Training"); the command line wins
  learner: shared
  steps: 150000                   # env steps = decisions (macro-moves of up to 8 cells; about 20 minutes on 2 cores)
  n_envs: 8
  eval_episodes: 200
  validate_episodes: 100          # greedy episodes per validation (held-out plants)
  dqn:
    hidden: [256, 256]
    gamma: 0.98                   # per cell (a macro-move of k cells is discounted by gamma^k): a horizon of ~50 cells
    lr: 0.0005
    batch_size: 256
    buffer_size: 100000
    learning_starts: 2000
    train_every: 2                # env steps (decisions) per gradient step
    n_step: 1
    double_dqn: true
    dueling: true                 # value + advantage head: no collapse on the seeds tried (README)
    target_update: soft
    tau: 0.005
    eps_anneal_steps: 15000
    reward_scale: 0.01            # rewards enter the replay buffer as reward x 0.01
    action_gap: pal               # persistent advantage learning (Bellemare et al. 2016): near-ties of Q made felt
    action_gap_alpha: 0.9
