# train_fleet: a tiny fleet for the fleet-learning test. An empty, calm 20 x 20 x 10 plant;
# two UAVs start on the west side and share two points on the east side, matched one each.
name: train_fleet
description: Two UAVs share two points on an empty, calm 20 x 20 x 10 plant.

world:
  bounds: [20, 20, 10]

obstacles: {fixed: [], random: []}

uavs:
  count: 2
  start: {low: [5, 3, 4], high: [7, 17, 5]}
  separation: 4.0

targets:
  mode: shared
  assignment: matching
  count: 2
  region: {low: [12, 3, 4], high: [13, 17, 5]}
  min_start_distance: 5.0
  clearance: 0.0

wind:
  speed_kmh: 0.0
  speed_jitter_kmh: 0.0
  vertical_kmh: 0.0
  gusts: {sigma_kmh: 0.0, tau_steps: 20.0}

battery:
  capacity: 1000.0

episode:
  max_steps: 30

sensing:
  ray_range: 2
  neighbors: 1


training:
  n_envs: 4
  eval_episodes: 40
  validate_every: 500
  validate_episodes: 20
  dqn:
    hidden: [64, 64]
    lr: 0.001
    learning_starts: 200
    batch_size: 32                # joint steps: 64 UAV transitions
    buffer_size: 20000
    eps_anneal_steps: 2000
    eps_end: 0.05
    tau: 0.01
