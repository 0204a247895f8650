# A plant made by the example plugins: pipe racks from the layout plugin `pipe_rack` and the
# wind from the wind plugin `valley` (both registered by this folder's pyproject.toml).
# Install the package first: pip install -e examples/plugin_package
name: pipe_rack_valley
description: One UAV inspects pipes on racks laid out by a plugin, in a valley wind plugin.

world:
  bounds: [50, 50, 14]

layout:
  plugin: pipe_rack               # entry point in group fleet.layouts (or module:function)
  params:                         # keyword arguments of pipe_rack()
    racks: [1, 2]
    length: [12, 24]
    height: [4, 7]
    area: [[18, 8], [30, 30]]

uavs:
  count: 1
  start: {low: [3, 5, 2], high: [10, 45, 6]}

targets:
  mode: common                    # one target, chosen among the layout's candidate points
  region: {low: [1, 1, 1], high: [49, 49, 13]}   # (used only by layouts without candidates)
  clearance: 1.5
  min_start_distance: 10.0

wind:
  model: valley                   # entry point in group fleet.wind (or module:factory)
  params: {speed_kmh: 12.0, axis_deg: 90.0, width: 12.0}
  gusts: {sigma_kmh: 1.5, tau_steps: 20.0}
  drift_gain: 0.01

battery: {capacity: 300.0}
episode: {max_steps: 60}

training:                         # tiny settings: a smoke run of a few hundred steps
  n_envs: 2
  eval_episodes: 2
  checkpoint_seconds: 30
  threads: 1
  dqn: {hidden: [32, 32], learning_starts: 64, batch_size: 32, buffer_size: 5000}
