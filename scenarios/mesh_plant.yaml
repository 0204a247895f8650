# mesh_plant: a plant built from triangle meshes, with plain YAML only.
# Two hyperboloid cooling towers (assets/cooling_tower.stl) and two lattice transmission
# towers (assets/lattice_tower.obj) carrying two power lines, plus a few random buildings each
# episode. Mesh paths are relative to this file. Needs trimesh: pip install "fleet-inspect[mesh]".
# The meshes come from examples/meshes/make_meshes.py.
# Every key is described in README.md ("Scenario format"); units: cells, degrees, km/h, steps.
name: mesh_plant
description: 3 UAVs inspect cooling towers and lattice towers loaded from STL/OBJ meshes.

world:
  bounds: [100, 100, 22]

obstacles:
  fixed:
    # cooling towers: 18 cells high, 7 cells base radius at scale 1 (origin: footprint centre)
    - {shape: mesh, file: assets/cooling_tower.stl, position: [40, 30, 0], scale: 1.0, yaw: 0, kind: cooling_tower}
    - {shape: mesh, file: assets/cooling_tower.stl, position: [40, 68, 0], scale: 0.85, yaw: 11.25, kind: cooling_tower}
    # lattice towers: 16 cells high, cross-arm from x = -6 to 6 at z = 14
    - {shape: mesh, file: assets/lattice_tower.obj, position: [72, 20, 0], kind: tower}
    - {shape: mesh, file: assets/lattice_tower.obj, position: [72, 80, 0], kind: tower}
    # the conductors hang from the cross-arm ends
    - {shape: capsule, start: [66.5, 20, 13.6], end: [66.5, 80, 13.6], radius: 0.15}
    - {shape: capsule, start: [77.5, 20, 13.6], end: [77.5, 80, 13.6], radius: 0.15}
  random:
    - kind: buildings
      count: [2, 4]
      footprint: [3, 8]
      height: [4, 9]
      region: {low: [55, 35], high: [90, 65]}
      yaw: [0, 90]

uavs:
  count: 3
  radius: 0.4
  step: 1.0
  start: {low: [5, 5, 2], high: [15, 95, 5]}
  separation: 4.0

targets:
  mode: shared                    # the fleet covers the points together
  count: 6
  region: {low: [25, 10, 2], high: [90, 90, 18]}
  radius: 1.5
  clearance: 2.0
  near_structures: 2.0            # points lie 2..4 cells from a structure's surface
  min_start_distance: 10.0

wind:
  speed_kmh: 20.0
  direction_deg: null
  gusts: {sigma_kmh: 3.0, tau_steps: 20.0}
  drift_gain: 0.01

battery: {capacity: 500.0}
episode: {max_steps: 400}
sensing: {neighbors: 2}
