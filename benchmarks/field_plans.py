"""Flight plans over many plants: clearance with the landing descents, 4D separation, mission
items and length against the oracle's route (``fleet plan``'s pipeline, one plant per seed).

    python benchmarks/field_plans.py                       # both models, 100 and 20 plants
    python benchmarks/field_plans.py --models fleet_inspection --seeds 10

For each model it flies ``fleet eval``'s plants (its evaluation seeds, as ``fleet plan
--seed``) and plans them as ``fleet plan`` does (smoothing, landings, deconfliction, the
report), then prints one table: the smallest clearance of any leg, take-off and landing
descents included, against ``uavs.radius`` + margin; the smallest distance of two airborne
UAVs at one moment against ``geo.separation``; mission items per UAV, smoothed against today's
merged route; and the total route length against the oracle's route through the same points
in the same order. Re-runnable on any retrained model (it reads the shipped manifest).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fleet.envs.geo import GeoFrame
from fleet.envs.scenario import load_scenario
from fleet.evaluate import eval_seed
from fleet.field.deconflict import deconflict
from fleet.field.flightplan import fly_plant, plan_fleet
from fleet.field.mission import mission_of
from fleet.field.report import preflight
from fleet.pretrained import manifest, pretrained_run
from fleet.runs import load_run

#: the models and their default number of plants
MODELS = {"fleet_inspection": 100, "power_station": 20}
#: items of a mission merged by today's planner: take-off + waypoints + land
BEFORE_EXTRA_ITEMS = 2


def plan_one(run, scenario, seed: int, margin_m: float, tolerance_m: float) -> dict:
    """``fleet plan``'s pipeline on one plant: the report, plus the UAVs without a plan."""
    mpc = scenario.geo.metres_per_cell
    flight = fly_plant(run.policy(None, scenario), scenario, seed)
    plans, failures = plan_fleet(flight, margin_m / mpc, tolerance_m / mpc)
    done = deconflict(plans, scenario)
    frame = GeoFrame(scenario.geo)
    missions = {p.agent: mission_of(p, frame) for p in done.plans}
    report = preflight(flight, done, missions, margin_m)
    report["failures"] = [(f.agent, f.reason) for f in failures]
    report["landings"] = [p.landing for p in done.plans]
    return report


def summarise(name: str, reports: list[dict], seconds: float, n_uavs: int) -> dict:
    """One row of the table."""
    rows = [u for r in reports for u in r["uavs"]]
    required = reports[0]["required"]
    oracle_ok = [r for r in reports if r["total"]["oracle_m"] is not None]
    route = sum(r["total"]["route_m"] for r in oracle_ok)
    oracle = sum(r["total"]["oracle_m"] for r in oracle_ok)
    seps = [r["total"]["separation_m"] for r in reports if r["total"]["separation_m"] is not None]
    landings = [k for r in reports for k in r["landings"]]
    reasons = [why for r in reports for _a, why in r["failures"]]
    return {
        "model": name,
        "plants": len(reports),
        "planned": f"{len(rows)} / {n_uavs * len(reports)}",
        "clearance": min(u["clearance_m"] for u in rows),
        "need_clearance": required["clearance_m"],
        "separation": min(seps),
        "need_separation": required["separation_m"],
        "holds": sum(r["total"]["holds_s"] for r in reports),
        "held_uavs": sum(1 for u in rows if u["holds_s"] + u["takeoff_delay_s"] > 0),
        "items": float(np.mean([u["mission_items"] for u in rows])),
        "before_items": float(np.mean([u["before_waypoints"] for u in rows])) + BEFORE_EXTRA_ITEMS,
        "route_vs_oracle": route / oracle,
        "before_vs_oracle": sum(r["total"]["before_length_m"] for r in oracle_ok) / oracle,
        "clear_spot": landings.count("clear spot"),
        "home": landings.count("home"),
        "conflicts_left": sum(len(r["unresolved"]) for r in reports),
        "no_plan": len(reasons),
        "reasons": reasons,
        "seconds": seconds,
    }


def run_model(name: str, n: int, margin: float, tolerance: float) -> dict:
    scenario = load_scenario(manifest()["models"][name]["scenario"]).final
    run = load_run(pretrained_run(name))
    t0 = time.perf_counter()
    reports = [plan_one(run, scenario, eval_seed(run.seed, k), margin, tolerance) for k in range(n)]
    return summarise(name, reports, time.perf_counter() - t0, scenario.uavs.count)


def table(rows: list[dict]) -> str:
    out = [
        "| model | plants | UAVs planned | min clearance m (need) | min 4D separation m (need) "
        "| holds s (UAVs held) | items / UAV (merged) | route / oracle (merged) "
        "| clear-spot landings | unresolved | s |",
        "|:---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        out.append(
            f"| `{r['model']}` | {r['plants']} | {r['planned']} | {r['clearance']:.2f} "
            f"({r['need_clearance']:.2f}) | {r['separation']:.2f} ({r['need_separation']:.2f}) "
            f"| {r['holds']:.0f} ({r['held_uavs']}) | {r['items']:.1f} ({r['before_items']:.1f}) "
            f"| {r['route_vs_oracle']:.3f}x ({r['before_vs_oracle']:.3f}x) | {r['clear_spot']} "
            f"| {r['conflicts_left']} | {r['seconds']:.0f} |"
        )
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default=",".join(MODELS), help="comma-separated")
    parser.add_argument("--seeds", type=int, help="plants per model (default: 100 and 20)")
    parser.add_argument("--margin", type=float, default=0.1, help="metres (fleet plan's)")
    parser.add_argument("--tolerance", type=float, default=0.5, help="metres (the merged route)")
    args = parser.parse_args()
    rows = []
    for name in args.models.split(","):
        row = run_model(name, args.seeds or MODELS[name], args.margin, args.tolerance)
        rows.append(row)
        print(f"{name}: done in {row['seconds']:.0f} s", flush=True)
    print(table(rows))
    for r in rows:
        for why in sorted(set(r["reasons"])):
            print(f"{r['model']}: no plan ({r['reasons'].count(why)}x): {why}")


if __name__ == "__main__":
    main()
