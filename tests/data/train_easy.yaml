# train_easy: a trivially easy plant for the learning test. No obstacles, no wind, one UAV
# that starts somewhere in a small box and a target about 6 cells away along +x.
name: train_easy
description: Empty calm 20 x 20 x 10 plant, target about 6 cells from the start.

world:
  bounds: [20, 20, 10]

obstacles: {fixed: [], random: []}

uavs:
  count: 1
  start: {low: [6, 8, 4], high: [7, 12, 5]}

targets:
  region: {low: [13, 8, 4], high: [13, 12, 5]}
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
  ray_range: 2                    # the walls of this small box are never far: short rays

training:
  n_envs: 4
  eval_episodes: 50
  validate_every: 500             # keep the best greedy snapshot: DQN's policy swings
  validate_episodes: 20
  dqn:
    hidden: [64, 64]
    lr: 0.001
    learning_starts: 200
    batch_size: 64
    buffer_size: 20000
    eps_anneal_steps: 2500
    eps_end: 0.05
    tau: 0.01
