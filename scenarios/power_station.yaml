# power_station: a plant-scale fleet. 24 UAVs share 96 inspection points on a 200 x 200 x 40
# station of two turbine halls, boiler houses, chimneys, cooling towers and a switchyard.
# A point counts once, for whoever reaches it first; the episode ends when all are inspected.
name: power_station
description: 24 UAVs cover 96 shared inspection points on a 200 x 200 x 40 power station.

world: {bounds: [200, 200, 40]}
obstacles:
  fixed:
    - {shape: box, center: [90, 70, 8], size: [44, 18, 16], yaw: 0}       # turbine hall A
    - {shape: box, center: [90, 130, 8], size: [44, 18, 16], yaw: 0}      # turbine hall B
    - {shape: box, center: [125, 70, 12], size: [14, 14, 24], yaw: 0}     # boiler house A
    - {shape: box, center: [125, 130, 12], size: [14, 14, 24], yaw: 0}    # boiler house B
    - {shape: cylinder, base: [150, 85, 0], radius: 3.0, height: 36}      # chimney A
    - {shape: cylinder, base: [150, 115, 0], radius: 3.0, height: 36}     # chimney B
    - {shape: cylinder, base: [60, 178, 0], radius: 10.0, height: 26}     # cooling tower A
    - {shape: cylinder, base: [105, 178, 0], radius: 10.0, height: 26}    # cooling tower B
    # switchyard: two rows of line towers, lines strung between them at two heights
    - {shape: cylinder, base: [170, 20, 0], radius: 0.6, height: 18}
    - {shape: cylinder, base: [170, 50, 0], radius: 0.6, height: 18}
    - {shape: cylinder, base: [190, 20, 0], radius: 0.6, height: 18}
    - {shape: cylinder, base: [190, 50, 0], radius: 0.6, height: 18}
    - {shape: capsule, start: [170, 20, 17.5], end: [170, 50, 17.5], radius: 0.15}
    - {shape: capsule, start: [190, 20, 17.5], end: [190, 50, 17.5], radius: 0.15}
    - {shape: capsule, start: [170, 20, 12], end: [170, 50, 12], radius: 0.15}
    - {shape: capsule, start: [190, 20, 12], end: [190, 50, 12], radius: 0.15}
    - {shape: box, center: [180, 35, 3], size: [8, 6, 6], yaw: 0}         # transformer
  random:
    - kind: buildings
      count: [6, 12]
      footprint: [4, 12]
      height: [6, 16]
      region: {low: [30, 20], high: [160, 190]}
      yaw: [0, 90]
uavs:
  count: 24
  radius: 0.4
  step: 1.0
  start: {low: [5, 5, 2], high: [20, 195, 6]}   # a launch strip along the west fence
  separation: 4.0
targets:
  mode: shared                    # the fleet covers the points together
  assignment: matching            # each flying UAV to its own point
  count: 96
  region: {low: [20, 10, 2], high: [195, 195, 34]}
  radius: 1.5
  clearance: 2.0
  near_structures: 3.0            # points lie 2..5 cells from a structure's surface
  spares: land                    # a UAV left without a point lands
  min_start_distance: 0.0
wind:
  speed_kmh: 35.0
  direction_deg: null
  gusts: {sigma_kmh: 5.0, tau_steps: 20.0}
  drift_gain: 0.01
battery: {capacity: 600.0}        # about 450 cells: a few points each, never all 96
rewards:
  target_weight: 8.0
  step: -1.0
  separation: -2.0
  separation_radius: 3.0
  team: false
episode: {max_steps: 600}
sensing: {neighbors: 3, occupancy_margin: 0.5}
geo:                              # where the station lies on Earth: fleet plan (docs/guide/field.md)
  origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}   # the cell (0, 0, 0); PX4's simulated home
  metres_per_cell: 1.0
  heading_deg: 90.0               # +x east, +y north
  finish: land
  cruise_speed: 5.0               # m/s
  separation: null                # 2 x radius + 2 m = 2.8 m between airborne UAVs at one moment
  max_altitude: 120.0             # m; the station's top (40 m) is the fence's ceiling

curriculum:
  window: 100
  stages:
    - name: open
      promote_at: 0.85
      overrides:
        obstacles: {random: []}
        wind: {speed_kmh: 10.0, gusts: {sigma_kmh: 1.0, tau_steps: 20.0}}
    - name: plant
      promote_at: 1.0
      overrides: {}

training:
  learner: shared
  steps: 200000                   # env steps (each moves up to 24 UAVs one cell)
  n_envs: 8
  eval_episodes: 200
  validate_every: 20000
  validate_episodes: 20
  dqn:
    hidden: [256, 256]
    gamma: 0.95
    lr: 0.0005
    batch_size: 11                # joint steps: 11 x 24 UAVs = 264 UAV rows per update
    buffer_size: 20000
    learning_starts: 1000
    train_every: 4
    double_dqn: true
    dueling: true
    mask_blocked: true
    mask_teammates: 2.0          # no move ending within 2 cells of a listed teammate (1.5 let UAVs collide)
    target_update: soft
    tau: 0.005
    eps_anneal_steps: 20000
    reward_scale: 0.01
