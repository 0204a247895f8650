# fleet_inspection: 4 UAVs share 12 inspection points on the plant's structures.
# A point counts once, for whoever reaches it first; the episode ends when all are inspected.
name: fleet_inspection
description: 4 UAVs cover 12 shared inspection points next to buildings, chimneys and lines.

world: {bounds: [100, 100, 22]}
obstacles:
  fixed:
    - {shape: box, center: [50, 50, 6], size: [24, 14, 12], yaw: 0}       # turbine hall
    - {shape: box, center: [72, 30, 8], size: [10, 10, 16], yaw: 30}      # boiler house
    - {shape: cylinder, base: [30, 70, 0], radius: 2.5, height: 20}       # chimney
    - {shape: cylinder, base: [70, 72, 0], radius: 6.0, height: 14}       # cooling tower
    - {shape: cylinder, base: [20, 30, 0], radius: 0.6, height: 13}       # line tower
    - {shape: cylinder, base: [45, 15, 0], radius: 0.6, height: 13}       # line tower
    - {shape: capsule, start: [20, 30, 12.5], end: [45, 15, 12.5], radius: 0.15}  # power line
  random:
    - kind: buildings
      count: [3, 6]
      footprint: [3, 8]
      height: [5, 10]
      region: {low: [15, 15], high: [85, 85]}
      yaw: [0, 90]
uavs:
  count: 4
  radius: 0.4
  step: 1.0
  start: {low: [5, 5, 2], high: [15, 95, 4]}
  separation: 4.0
flight: {macro_cells: 8, stop_drift: true}   # up to 8 cells a decision, stopping where the drift closes on an obstacle (docs/guide/environment.md "Macro-moves")
targets:
  mode: shared                    # the fleet covers the points together
  assignment: matching            # each flying UAV to its own point (README "Fleets")
  count: 12
  region: {low: [10, 10, 2], high: [90, 90, 18]}
  radius: 1.5
  clearance: 2.0
  near_structures: 3.0            # points lie 2..5 cells from a structure's surface
  spares: land                    # a UAV left without a point lands (outcome landed), not hovers
  min_start_distance: 0.0
wind:
  speed_kmh: 30.0
  direction_deg: null
  gusts: {sigma_kmh: 4.0, tau_steps: 20.0}
  drift_gain: 0.01
battery: {capacity: 500.0}
rewards:
  target_weight: 8.0              # as single_uav: one step of progress stands out of the TD noise
  step: -1.0                      # a time cost (not in the paper)
  distance: octile                # progress on the 26-move lattice, as single_uav
  turn: -2.0                      # a cost per change of the commanded move, as single_uav
  length: -2.0                    # a cost per commanded cell: a diagonal costs its length, as single_uav
  separation: -2.0                # per step, x sum over teammates of max(0, 1 - d / radius)
  separation_radius: 3.0
  team: false
episode: {max_steps: 400}
sensing: {neighbors: 3, occupancy_margin: 0.5}  # README "Fleets": a wider berth than the cell centre
geo:                              # where the plant lies on Earth: fleet plan (docs/guide/field.md)
  origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}   # the cell (0, 0, 0); PX4's simulated home
  metres_per_cell: 1.0
  heading_deg: 90.0               # +x east, +y north
  finish: land

curriculum:
  window: 100
  stages:
    - name: open
      promote_at: 0.85            # fraction of the points inspected
      overrides:
        obstacles: {random: []}
        wind: {speed_kmh: 10.0, gusts: {sigma_kmh: 1.0, tau_steps: 20.0}}
    - name: plant
      promote_at: 1.0
      overrides: {}

training:
  learner: shared
  steps: 160000                   # env steps = decisions (each moves 4 UAVs, macro-moves of up to 8 cells)
  n_envs: 8
  eval_episodes: 200
  validate_every: 16000
  validate_episodes: 50
  dqn:
    hidden: [256, 256]
    gamma: 0.98                   # per cell (a macro-move of k cells: 0.98^k), as single_uav
    lr: 0.0005
    batch_size: 64                # joint steps: 64 x 4 UAVs = 256 UAV transitions per update
    buffer_size: 100000
    learning_starts: 2000
    train_every: 3
    double_dqn: true
    dueling: true
    mask_blocked: true              # never a move into a blocked cell (README "Fleets")
    mask_teammates: 1.5             # nor one that ends within 1.5 cells of a teammate
    target_update: soft
    tau: 0.005
    eps_anneal_steps: 20000
    reward_scale: 0.01
    action_gap: pal               # persistent advantage learning (Bellemare et al. 2016), as single_uav
    action_gap_alpha: 0.9
