# runs_tiny: a small plant for the eval / compare / render tests (runs of 300 steps take seconds).
# Two UAVs share three inspection points around one fixed building and one random one.
name: runs_tiny
description: A 30 x 30 x 12 plant, two UAVs, three shared points, light wind, 30-step episodes.

world:
  bounds: [30, 30, 12]

obstacles:
  fixed:
    - {shape: box, center: [16, 15, 3], size: [4, 6, 6], yaw: 0}
  random:
    - kind: buildings
      count: [0, 1]
      footprint: [2, 3]
      height: [3, 6]
      region: {low: [12, 5], high: [20, 25]}

uavs:
  count: 2
  start: {low: [2, 2, 2], high: [8, 28, 5]}
  separation: 3.0

targets:
  mode: shared
  count: 3
  region: {low: [18, 2, 2], high: [28, 28, 8]}
  clearance: 1.0
  min_start_distance: 8.0

wind:
  speed_kmh: 5.0
  gusts: {sigma_kmh: 1.0, tau_steps: 20.0}

episode:
  max_steps: 30

training:
  n_envs: 2
  eval_episodes: 4
  dqn: {hidden: [32, 32], learning_starts: 64, batch_size: 32, buffer_size: 5000}
