"""To the field: a trained fleet as files an autopilot flies and as a plain policy.

One sub-package per face, as :mod:`fleet.cli` and :mod:`fleet.view`. Nothing is imported
here, so ``fleet plan --help`` stays torch-free; import the module you need:

- :mod:`fleet.field.flightplan`: one plant flown greedily (``fleet eval``'s rollout), every
  UAV's route merged, FCL-checked and split back; the plans of a fleet;
- :mod:`fleet.field.landing`: every landing descent swept with FCL, and a clear spot nearby
  where the column below the route's end is blocked;
- :mod:`fleet.field.smoothing`: string-pulling of the flown path (shortcuts whose swept capsule
  is clear and that keep the way around each structure), inspection points kept;
- :mod:`fleet.field.deconflict`: the missions in time (4D): profiles, the separation of every
  pair, holds that resolve conflicts;
- :mod:`fleet.field.geofence`: the plant's footprint and ceiling, and ``geo.max_altitude``;
- :mod:`fleet.field.report`: the pre-flight report (``report.json``) and the oracle's route;
- :mod:`fleet.field.mission`: QGroundControl ``.plan``, ``QGC WPL 110`` and KML files;
- :mod:`fleet.field.deploy`: ``fleet.load_policy``, the greedy policy behind a torch-free face;
- :mod:`fleet.field.onnx_export`: ``fleet export --onnx`` and its parity check.
"""
