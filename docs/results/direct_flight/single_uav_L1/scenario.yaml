name: su_L1
description: The paper's power plant with one UAV, box buildings, wind and a battery.
world:
  bounds:
  - 100
  - 100
  - 22
obstacles:
  fixed: []
  random:
  - kind: buildings
    count:
    - 6
    - 12
    footprint:
    - 2
    - 20
    height:
    - 9
    - 13
    region:
      low:
      - 10
      - 10
      high:
      - 90
      - 90
    yaw:
    - 0
    - 0
uavs:
  count: 1
  radius: 0.4
  step: 1.0
  start:
    low:
    - 15
    - 10
    - 3
    high:
    - 30
    - 90
    - 7
  separation: 3.0
  mutual_collisions: true
targets:
  mode: common
  count: 1
  region:
    low:
    - 60
    - 10
    - 3
    high:
    - 90
    - 90
    - 15
  radius: 1.5
  clearance: 2.0
  min_start_distance: 30.0
wind:
  speed_kmh: 30.0
  speed_jitter_kmh: 5.0
  direction_deg: null
  reference_height: 10.0
  shear_exponent: 0.14
  vertical_kmh: 0.0
  gusts:
    sigma_kmh: 4.0
    tau_steps: 20.0
  drift_gain: 0.01
battery:
  capacity: 250.0
  hover: 0.5
  horizontal: 0.6
  climb: 1.2
  descend: 0.2
  headwind: 0.01
  wind_hover: 0.01
rewards:
  climb_weight: -0.07
  target_weight: 8.0
  distance: euclidean
  proximity_scaling: false
  proximity_cap: 5.0
  reach: 500.0
  crash: -500.0
  timeout: -30.0
  battery_empty: -30.0
  idle: -1.0
  step: -1.0
  energy: 0.0
  turn: -2.0
  length: -1.0
  team: false
episode:
  max_steps: 200
sensing:
  neighbors: 3
  clearance_range: 8.0
  neighbor_range: 20.0
curriculum:
  window: 100
  stages:
  - name: open
    promote_at: 0.9
    overrides:
      obstacles:
        random: []
      wind:
        speed_kmh: 10.0
        gusts:
          sigma_kmh: 1.0
          tau_steps: 20.0
  - name: sparse
    promote_at: 0.9
    overrides:
      obstacles:
        random:
        - kind: buildings
          count:
          - 3
          - 6
          footprint:
          - 2
          - 14
          height:
          - 9
          - 13
          region:
            low:
            - 10
            - 10
            high:
            - 90
            - 90
      wind:
        speed_kmh: 20.0
  - name: plant
    promote_at: 1.0
    overrides: {}
training:
  learner: shared
  steps: 50000
  n_envs: 8
  eval_episodes: 200
  validate_episodes: 100
  validate_tie_breaks: false
  dqn:
    hidden:
    - 256
    - 256
    gamma: 0.95
    lr: 0.0005
    batch_size: 256
    buffer_size: 100000
    learning_starts: 2000
    train_every: 2
    n_step: 1
    double_dqn: true
    dueling: true
    target_update: soft
    tau: 0.005
    eps_anneal_steps: 15000
    reward_scale: 0.01
  validate_every: 5000
flight:
  macro_cells: 8
