# train_curriculum: train_easy with a two-stage curriculum whose first stage any policy passes
# (the target's radius covers every start, so the first move reaches it).
name: train_curriculum
description: Empty calm plant; stage 0 is won by any first move, stage 1 is the plant as written.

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
  gusts: {sigma_kmh: 0.0, tau_steps: 20.0}

episode:
  max_steps: 30

curriculum:
  window: 4
  stages:
    - name: giant-target
      promote_at: 0.5
      overrides: {targets: {radius: 10.0}}
    - name: plant
      promote_at: 1.0
      overrides: {}

training:
  n_envs: 2
  eval_episodes: 2
  dqn: {hidden: [32, 32], learning_starts: 64, batch_size: 32, buffer_size: 5000}
