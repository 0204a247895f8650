# substation: power lines as capsules strung between towers (cylinders), transformers as boxes.
name: substation
description: 2 UAVs fly through a substation of power lines; one common target beyond it.

world: {bounds: [100, 100, 22]}
obstacles:
  fixed:
    # three parallel lines between two rows of towers, across the whole route
    - {shape: cylinder, base: [50, 10, 0], radius: 0.6, height: 15}
    - {shape: cylinder, base: [50, 50, 0], radius: 0.6, height: 15}
    - {shape: cylinder, base: [50, 90, 0], radius: 0.6, height: 15}
    - {shape: capsule, start: [50, 10, 14], end: [50, 50, 14], radius: 0.15}
    - {shape: capsule, start: [50, 50, 14], end: [50, 90, 14], radius: 0.15}
    - {shape: capsule, start: [50, 10, 10], end: [50, 50, 10], radius: 0.15}
    - {shape: capsule, start: [50, 50, 10], end: [50, 90, 10], radius: 0.15}
    - {shape: capsule, start: [50, 10, 6], end: [50, 50, 6], radius: 0.15}
    - {shape: capsule, start: [50, 50, 6], end: [50, 90, 6], radius: 0.15}
    - {shape: box, center: [40, 30, 2.5], size: [6, 4, 5], yaw: 0}        # transformer
    - {shape: box, center: [40, 70, 2.5], size: [6, 4, 5], yaw: 0}        # transformer
    - {shape: sphere, center: [60, 50, 3], radius: 2.0}                   # tank
  random:
    - kind: power_lines
      count: [1, 2]
      span: [15, 30]
      line_height: [8, 12]
      region: {low: [60, 15], high: [85, 85]}
uavs:
  count: 2
  radius: 0.4
  step: 1.0
  start: {low: [10, 10, 3], high: [25, 90, 8]}
  separation: 4.0
targets:
  mode: common
  count: 1
  region: {low: [70, 10, 3], high: [90, 90, 15]}
  radius: 1.5
  clearance: 2.0
  min_start_distance: 40.0
wind:
  speed_kmh: 25.0
  direction_deg: null
  gusts: {sigma_kmh: 4.0, tau_steps: 20.0}
  drift_gain: 0.01
battery: {capacity: 250.0}
episode: {max_steps: 200}
