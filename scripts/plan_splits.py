"""How often ``fleet plan``'s merge makes a segment unsafe: splits back over many plants.

Flies a run's greedy policy (``fleet plan``'s flight, :func:`fleet.field.flightplan.fly_plant`) on
``--plants`` plants (``fleet eval``'s evaluation seeds 0, 1, ...) and plans every UAV at each
merge tolerance, printing a table: UAVs planned, UAVs without a plan and why, waypoints,
segments checked (every one passes the FCL check once split back) and segments split back.

    python scripts/plan_splits.py                      # pretrained:fleet_inspection, 100 plants
    python scripts/plan_splits.py --plants 10 --margin 0.2
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from collections.abc import Sequence

from fleet.evaluate import eval_seed
from fleet.field.flightplan import DEFAULT_MARGIN_M, fly_plant, plan_fleet, segments_hit
from fleet.pretrained import resolve_run_arg
from fleet.runs import load_run

TOLERANCES_M = (0.0, 0.5, 1.0, 2.0)


def _why(reason: str) -> str:
    """A failure's reason in a word or two (the table's last column)."""
    if "margin" in reason:
        return "within the margin"
    return reason.split(": ")[-1]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", nargs="?", default="pretrained:fleet_inspection")
    parser.add_argument("--plants", type=int, default=100)
    parser.add_argument("--margin", type=float, default=DEFAULT_MARGIN_M, help="metres")
    args = parser.parse_args(argv)
    run_dir, _ = resolve_run_arg(args.run)
    run = load_run(run_dir)
    scenario = run.scenario.final
    mpc = scenario.geo.metres_per_cell if scenario.geo else 1.0
    policy = run.policy(None, scenario)
    rows = {tol: Counter() for tol in TOLERANCES_M}
    t0 = time.monotonic()
    for k in range(args.plants):
        flight = fly_plant(policy, scenario, eval_seed(run.seed, k))
        for tol, row in rows.items():
            plans, failures = plan_fleet(flight, args.margin / mpc, tol / mpc)
            row["plans"] += len(plans)
            row["splits"] += sum(p.before[2] for p in plans)  # the merged route's
            row["waypoints"] += sum(p.before[0] for p in plans)
            row["split_uavs"] += sum(p.before[2] > 0 for p in plans)
            radius = scenario.uavs.radius + args.margin / mpc
            for p in plans:  # every written (smoothed) segment passes the check
                hit = segments_hit(p.waypoints[:-1], p.waypoints[1:], flight.obstacles, radius)
                row["segments"] += len(hit)
                row["failing"] += int(hit.sum())
            for f in failures:
                row["no plan: " + _why(f.reason)] += 1
    took = time.monotonic() - t0
    print(
        f"{args.run}: {args.plants} plants (eval seeds of seed {run.seed}), margin "
        f"{args.margin:g} m, {took:.0f} s\n"
    )
    print(
        "| merge tolerance | UAVs planned | waypoints | segments | failing | split back "
        "| UAVs with a split | no plan |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|:---|")
    for tol, row in rows.items():
        failed = ", ".join(
            f"{k[9:]} {v}" for k, v in sorted(row.items()) if k.startswith("no plan: ")
        )
        print(
            f"| {tol:g} m | {row['plans']} | {row['waypoints']} | {row['segments']} | "
            f"{row['failing']} | {row['splits']} | {row['split_uavs']} | {failed or '—'} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
