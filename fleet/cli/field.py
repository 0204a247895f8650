"""``fleet plan`` and ``fleet export``: from a trained fleet to files for the field.

``fleet plan`` flies a run's greedy policy on one plant and writes each UAV's mission
(QGroundControl ``.plan``, ``QGC WPL 110`` ``.waypoints``), the fleet's KML and the pre-flight
report (``report.json``): smoothed legs, checked landings, a geofence, and holds that keep the
UAVs ``geo.separation`` apart in time (:mod:`fleet.field`); ``fleet export``
writes the run's Q-network and masks as ONNX. Registered in :func:`fleet.cli.build_parser` by
:func:`add_field_parsers`. See docs/guide/field.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fleet.cli.common import CliError, seed_int

#: exit code of ``fleet plan`` when some UAV gets no plan or a conflict is unresolved (the
#: others' plans are written)
EXIT_SOME_FAILED = 1
FORMATS = ("plan", "wpl", "kml")
DEFAULT_MARGIN_M = 0.1  # fleet.field.flightplan.DEFAULT_MARGIN_M (not imported: torch-free)
DEFAULT_TOLERANCE_M = 0.5
GEO_HINT = (
    "add a geo: section to the scenario, e.g. geo: {origin: {lat: 47.3977, lon: 8.5456, "
    "alt: 488.0}, metres_per_cell: 1.0, heading_deg: 90.0} (see docs/guide/field.md), or "
    "pass --scenario FILE with one"
)


def _formats(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [n for n in names if n not in FORMATS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"expected some of {','.join(FORMATS)}, comma-separated, got {text!r}"
        )
    return list(dict.fromkeys(names))


def _metres(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres, got {text!r}") from None
    if not 0 <= value <= 100:
        raise argparse.ArgumentTypeError(f"must be within [0, 100] metres, got {text}")
    return value


def add_field_parsers(sub) -> None:
    """Add ``plan`` and ``export`` to the ``fleet`` sub-command parsers."""
    p = sub.add_parser(
        "plan",
        help="flight plans (QGroundControl .plan, QGC WPL, KML) of a run's greedy flight",
        description="Fly a run's greedy policy (as fleet eval does) on one plant and write, "
        "for every UAV that finishes, its mission as a QGroundControl plan and QGC WPL 110 "
        "waypoints, the fleet's routes as KML, and a pre-flight report (report.json). Needs "
        "the scenario's geo: section. The flown path is smoothed; every leg and every landing "
        "descent is checked with FCL as the capsule the UAV sweeps (radius + --margin); the "
        "missions are checked in time against geo.separation and given holds where they "
        "conflict. Exit code 1 when some UAV gets no plan or a conflict is unresolved.",
    )
    p.add_argument(
        "run_dir",
        type=Path,
        metavar="RUN_DIR",
        help="a finished run folder, or pretrained:NAME for a model shipped with fleet",
    )
    p.add_argument(
        "--scenario",
        type=Path,
        metavar="FILE",
        help="the plant (default: the run's; a pretrained model's shipped scenario)",
    )
    p.add_argument(
        "--seed",
        type=seed_int,
        help="reset seed of the plant, which draws its random parts (default: fleet eval's "
        "first plant)",
    )
    p.add_argument("--out", type=Path, required=True, help="folder for the files")
    p.add_argument(
        "--format",
        type=_formats,
        default=list(FORMATS),
        help="comma-separated, from plan,wpl,kml (default: all)",
    )
    p.add_argument(
        "--margin",
        type=_metres,
        default=DEFAULT_MARGIN_M,
        help="metres added to the UAV's radius in the segment check (default %(default)s)",
    )
    p.add_argument(
        "--tolerance",
        type=_metres,
        default=DEFAULT_TOLERANCE_M,
        help="metres a merged leg of the report's 'before' route (today's merge) may stray "
        "from the flown positions (default %(default)s)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=cmd_plan)

    e = sub.add_parser(
        "export",
        help="a run's Q-network and action masks as ONNX",
        description="Write RUN_DIR's Q-network with the action masks it applies as an ONNX "
        "graph (observation (B, N, D) -> q (B, N, 27), action (B, N)), and check it with "
        "onnxruntime against torch. Needs pip install 'fleet-inspect[field]'.",
    )
    e.add_argument(
        "run_dir", type=Path, metavar="RUN_DIR", help="a finished run folder, or pretrained:NAME"
    )
    e.add_argument("--onnx", type=Path, required=True, metavar="FILE", help="the .onnx file")
    e.add_argument("--quiet", action="store_true", help="print nothing")
    e.set_defaults(func=cmd_export)


# ---------------------------------------------------------------------- plan
def _plan_scenario(args: argparse.Namespace, run, pretrained: str | None):
    from fleet.envs.scenario import load_scenario

    if args.scenario is not None:
        scenario = load_scenario(args.scenario)
        run.check_scenario(scenario.final, str(args.scenario))
        return scenario.final, str(args.scenario)
    if pretrained is not None:  # pretrained_run checked that the shipped scenario is its plant
        from fleet.pretrained import manifest

        name = manifest()["models"][pretrained]["scenario"]
        return load_scenario(name).final, name
    return run.scenario.final, str(args.run_dir)


def cmd_plan(args: argparse.Namespace) -> int:
    from fleet.envs.geo import GeoFrame
    from fleet.evaluate import eval_seed
    from fleet.field.deconflict import deconflict
    from fleet.field.flightplan import PlanFailure, fly_plant, plan_fleet
    from fleet.field.mission import mission_of
    from fleet.field.report import preflight, report_table
    from fleet.pretrained import resolve_run_arg
    from fleet.runs import load_run

    run_dir, pretrained = resolve_run_arg(args.run_dir)
    run = load_run(run_dir)
    scenario, name = _plan_scenario(args, run, pretrained)
    if scenario.geo is None:
        raise CliError(f"{name}: no geo: section, so no place on Earth to plan for; {GEO_HINT}")
    if args.out.exists() and not args.out.is_dir():
        raise CliError(f"--out {args.out}: is a file")
    seed = eval_seed(run.seed, 0) if args.seed is None else args.seed
    frame = GeoFrame(scenario.geo)
    mpc = scenario.geo.metres_per_cell
    flight = fly_plant(run.policy(None, scenario), scenario, seed)
    plans, failures = plan_fleet(flight, args.margin / mpc, args.tolerance / mpc)
    done = deconflict(plans, scenario)
    for c in done.unresolved:
        where = ", ".join(f"{v:.1f}" for v in c.place)
        failures.append(
            PlanFailure(
                c.a,
                f"its mission comes within {c.distance:.2f} m of {c.b}'s at t = {c.time:.1f} s "
                f"after take-off, at ({where}) m of the grid, and no hold within "
                f"geo.max_hold ({scenario.geo.max_hold:g} s) resolves it",
            )
        )
    missions = {p.agent: mission_of(p, frame) for p in done.plans}
    report = preflight(flight, done, missions, args.margin)
    try:
        written = _write_plans(args, scenario, flight, done.plans, missions, frame, report)
    except OSError as exc:
        raise CliError(f"--out {args.out}: cannot write there ({exc.strerror or exc})") from None
    if not args.quiet:
        print(
            f"fleet plan: {scenario.name}, plant seed {seed}, margin {args.margin:g} m, "
            f"cruise {scenario.geo.cruise_speed:g} m/s\n"
        )
        print(report_table(report))
        if written:
            print(f"saved: {args.out}/ ({', '.join(written)})")
    for f in failures:
        print(f"fleet plan: {f.agent}: no plan: {f.reason}", file=sys.stderr)
    return EXIT_SOME_FAILED if failures else 0


def _write_plans(args, scenario, flight, plans, missions, frame, report) -> list[str]:
    from fleet.field.geofence import ceiling_m, fence_json
    from fleet.field.mission import fleet_kml, qgc_plan, qgc_wpl, write_json

    args.out.mkdir(parents=True, exist_ok=True)
    fence, ceiling = fence_json(scenario, frame), ceiling_m(scenario)
    written = []
    for plan in plans:
        mission = missions[plan.agent]
        if "plan" in args.format:
            (args.out / f"{plan.agent}.plan").write_bytes(
                write_json(qgc_plan(mission, scenario.geo, fence, ceiling))
            )
            written.append(f"{plan.agent}.plan")
        if "wpl" in args.format:
            (args.out / f"{plan.agent}.waypoints").write_text(qgc_wpl(mission))
            written.append(f"{plan.agent}.waypoints")
    if "kml" in args.format:
        text = fleet_kml(
            f"{scenario.name} (seed {flight.seed})", plans, flight.targets, flight.obstacles, frame
        )
        (args.out / "fleet.kml").write_text(text)
        written.append("fleet.kml")
    (args.out / "report.json").write_bytes(write_json(report))
    written.append("report.json")
    return written


# ---------------------------------------------------------------------- export
def cmd_export(args: argparse.Namespace) -> int:
    from fleet.pretrained import resolve_run_arg
    from fleet.runs import load_run

    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        raise CliError(
            "--onnx needs onnx and onnxruntime: pip install 'fleet-inspect[field]'"
        ) from None
    from fleet.field.onnx_export import export_onnx, onnx_session, parity, recorded_observations

    if args.onnx.is_dir():
        raise CliError(f"--onnx {args.onnx}: is a folder")
    run_dir, _ = resolve_run_arg(args.run_dir)
    run = load_run(run_dir)
    try:
        export_onnx(run.qnet, args.onnx, run.dims["obs_dim"], run.dims["n_agents"])
    except OSError as exc:
        raise CliError(f"--onnx {args.onnx}: cannot write there ({exc.strerror or exc})") from None
    check = parity(run.qnet, onnx_session(args.onnx), recorded_observations(run, 1000))
    if not args.quiet:
        print(
            f"fleet export: {args.onnx} (observation (B, {run.dims['n_agents']}, "
            f"{run.dims['obs_dim']}) -> q, action)"
        )
        print(f"checked on {check['decisions']} recorded decisions: {json.dumps(check)}")
        if not run.rule.is_plain:
            print(
                f"note: the run's greedy rule ({run.rule.label()}) is not in the graph; "
                "its action output is the plain argmax (fleet.load_policy flies the rule)"
            )
    return 0
