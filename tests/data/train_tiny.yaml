# train_tiny: a small plant for fast `fleet train` tests (runs of a few hundred steps take seconds).
name: train_tiny
description: A 30 x 30 x 12 plant, two small buildings, light wind, short episodes.

world:
  bounds: [30, 30, 12]

obstacles:
  random:
    - kind: buildings
      count: [1, 2]
      footprint: [2, 4]
      height: [4, 8]
      region: {low: [12, 5], high: [18, 25]}

uavs:
  count: 1
  start: {low: [2, 2, 2], high: [8, 28, 6]}

targets:
  region: {low: [20, 2, 2], high: [28, 28, 8]}
  min_start_distance: 8.0

wind:
  speed_kmh: 5.0
  gusts: {sigma_kmh: 1.0, tau_steps: 20.0}

episode:
  max_steps: 30

training:
  n_envs: 2
  eval_episodes: 4
  checkpoint_seconds: 0.5
  dqn: {hidden: [32, 32], learning_starts: 64, batch_size: 32, buffer_size: 5000}
