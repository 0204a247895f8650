# paper_fleet15: the paper's public code flew 15 UAVs, each alone, at one common target and
# scored the SUM of their rewards (its "score near 9,000" is that sum, ~600 per UAV).
# Same plant and constants as the paper; UAVs do not collide with each other, as there.
name: paper_fleet15
description: 15 UAVs, one common target, the paper's constants; the score is the fleet's sum.

world: {bounds: [100, 100, 22]}
obstacles:
  random:
    - kind: buildings
      count: [8, 16]
      footprint: [3, 16]
      height: [9, 13]
      region: {low: [35, 10], high: [75, 90]}
uavs:
  count: 15
  radius: 0.4
  step: 1.0
  start: {low: [15, 10, 3], high: [30, 90, 7]}
  separation: 2.0
  mutual_collisions: false        # each UAV flies alone, as in the paper's code
targets:
  mode: common
  count: 1
  region: {low: [60, 10, 3], high: [90, 90, 15]}
  radius: 1.5
  clearance: 2.0
  min_start_distance: 30.0
wind:
  speed_kmh: 30.0
  direction_deg: null
  gusts: {sigma_kmh: 4.0, tau_steps: 20.0}
  drift_gain: 0.01
battery: {capacity: 250.0}
rewards:
  climb_weight: -0.07
  target_weight: 2.0
  reach: 500.0
  crash: -500.0
  timeout: -30.0
  battery_empty: -30.0
  idle: -1.0
episode: {max_steps: 200}
sensing: {neighbors: 0, occupancy_margin: 0.5}  # teammates are no obstacle; a wider berth (README)

curriculum:                       # as single_uav: open plant, then sparse, then the plant
  window: 50
  stages:
    - name: open
      promote_at: 0.9             # fraction of the UAVs that reached the target
      overrides:
        obstacles: {random: []}
        wind: {speed_kmh: 10.0, gusts: {sigma_kmh: 1.0, tau_steps: 20.0}}
    - name: sparse
      promote_at: 0.9
      overrides:
        obstacles: {random: [{kind: buildings, count: [4, 8], footprint: [3, 12], height: [9, 13], region: {low: [35, 10], high: [75, 90]}}]}
        wind: {speed_kmh: 20.0}
    - name: plant
      promote_at: 1.0
      overrides: {}

training:                         # one env step moves 15 UAVs: small joint batches, an update every step
  learner: shared
  steps: 60000
  n_envs: 8
  eval_episodes: 200
  validate_every: 10000
  validate_episodes: 20
  dqn:
    hidden: [256, 256]
    gamma: 0.95
    lr: 0.0005
    batch_size: 16                # joint steps: 16 x 15 UAVs = 240 UAV transitions per update
    buffer_size: 20000            # joint steps: 300,000 UAV transitions
    learning_starts: 500
    train_every: 1
    double_dqn: true
    dueling: true
    target_update: soft
    tau: 0.005
    eps_anneal_steps: 6000
    reward_scale: 0.01
