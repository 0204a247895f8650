# wind_field: the wind from a gridded field (a CFD export) instead of the power law.
# One building (the block the field was computed around) and a wind that rises in front of it,
# speeds up over its roof and rolls into a rotor in its wake (assets/plant_field.npz,
# written by examples/wind/make_field.py). Gusts are added on top of the field.
# Every key is described in README.md ("Scenario format"); units: cells, degrees, km/h, steps.
name: wind_field
description: 2 UAVs cross a building's wake in a gridded wind field (trilinear interpolation).

world:
  bounds: [100, 100, 22]

obstacles:
  fixed:
    - {shape: box, center: [50, 50, 6], size: [16, 16, 12], yaw: 0}   # the block of the field
  random: []

uavs:
  count: 2
  radius: 0.4
  step: 1.0
  start: {low: [10, 35, 2], high: [25, 65, 8]}
  separation: 4.0

targets:
  mode: common
  count: 1
  region: {low: [62, 40, 2], high: [80, 60, 10]}   # in the lee of the building: the rotor
  radius: 1.5
  clearance: 2.0
  min_start_distance: 30.0

wind:
  model: field                    # power_law (default) | field | a plugin (fleet scenarios list)
  params:
    file: assets/plant_field.npz   # x (X,), y (Y,), z (Z,), u (X, Y, Z, 3) km/h; relative to this file
    scale: 1.0                    # multiplies the field's speeds
  gusts: {sigma_kmh: 3.0, tau_steps: 20.0}
  drift_gain: 0.01

battery: {capacity: 400.0}
episode: {max_steps: 300}
