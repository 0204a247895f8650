"""Pack a finished run as the pretrained model NAME and write its manifest entry.

    python scripts/make_pretrained.py RUN_DIR --name NAME [--trained-commit SHA]
        [--machine TEXT] [--episodes 200]
    python scripts/make_pretrained.py --reevaluate NAME [--machine TEXT]

Copies the run's config.json, model.pt and summary.json into fleet/pretrained/NAME/,
evaluates it as ``fleet eval RUN_DIR`` does (the run's seed, its unseen evaluation plants,
the oracle for the ratios) with the plain argmax and, where the run's settings set greedy
tie-break rules, with them too, and writes NAME's entry of fleet/pretrained/manifest.json
(the other entries are kept). Then ``python scripts/headline.py --write`` puts the numbers
in the README.

``--reevaluate NAME`` flies a packed model's evaluation again at this commit (the same
policies, plants and files) and replaces only its ``evaluation`` entry: for a change of the
env's rules that the model's weights do not depend on (such as how a spare lands).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from fleet.envs.scenario import load_scenario
from fleet.policy import GreedyRule
from fleet.pretrained import FILES, MANIFEST_FORMAT, scenario_sha256, sha256_file
from fleet.runs import LoadedRun, evaluate_run, load_run
from fleet.settings import TIE_BREAKS

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "fleet" / "pretrained"  # the tree's copy, not an installed one
#: what a policy row keeps of fleet eval's metrics (rates per UAV flight, ratios to the oracle)
RATES = (
    "reached_rate",
    "inspected_rate",
    "crashed_rate",
    "crash_obstacle_rate",
    "crash_uav_rate",
    "crash_ground_rate",
    "crash_landing_rate",
    "battery_rate",
    "timeout_rate",
)
RATIOS = ("length_ratio", "turns_ratio")


def _rules(run: LoadedRun, scenario_rules: bool) -> list[tuple[str, GreedyRule, str]]:
    """The policies to evaluate, as (label, rule, where the rule comes from): the plain argmax,
    and the rule-aided one when the run's settings set tie-break rules (or, with
    ``scenario_rules``, the shipped scenario's rules, or :data:`fleet.settings.TIE_BREAKS`
    where it sets none)."""
    plain = GreedyRule()
    rows = [("plain argmax", plain, "none")]
    if not run.rule.is_plain:
        rows.append(("argmax + tie-breaks", run.rule, "run settings"))
    elif scenario_rules:
        rule = GreedyRule.from_settings(load_scenario(run.scenario.name).training.get("greedy", {}))
        if not rule.is_plain:
            rows.append(("argmax + tie-breaks", rule, "scenario file"))
        else:
            rows.append(("argmax + tie-breaks", TIE_BREAKS, "fleet eval --tie-breaks"))
    return rows


def machine_text() -> str:
    """This machine in a few words: cores, CPU model, architecture, OS."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count()
    return f"{cores}-core {cpu or 'CPU'}, {platform.machine()}, {platform.system()}"


def git_head() -> str:
    """The commit of this checkout (``unknown`` outside git); warns when the tree is dirty."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    if dirty:
        print(f"make_pretrained: warning: uncommitted changes on top of {head}", file=sys.stderr)
    return head


def evaluation(run: LoadedRun, episodes: int, scenario_rules: bool) -> list[dict[str, Any]]:
    """One row per policy of :func:`_rules`: its rates and ratios on the run's evaluation plants."""
    rows = []
    for label, rule, source in _rules(run, scenario_rules):
        t0 = time.monotonic()
        metrics = evaluate_run(run, None, episodes, run.seed, oracle=True, rule=rule).metrics()
        print(f"  {label}: {episodes} episodes in {time.monotonic() - t0:.0f} s", flush=True)
        rows.append(
            {
                "policy": label,
                "rule": rule.to_json(),
                "rule_from": source,
                "rates": {k: metrics[k].value for k in RATES},
                **{k: metrics[k].value for k in RATIOS},
            }
        )
    return rows


def make(
    run_dir: Path,
    name: str,
    episodes: int,
    trained_commit: str | None = None,
    machine: str | None = None,
    root: Path | None = None,
    scenario_rules: bool = False,
) -> dict[str, Any]:
    """Copy ``run_dir`` to ``root/name`` and write its manifest entry; returns the entry."""
    root = root or PACKAGE
    run = load_run(run_dir)  # a RunError when it is not a finished run
    config = json.loads((run_dir / "config.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    folder = root / name
    folder.mkdir(parents=True, exist_ok=True)
    for file in FILES:
        if (run_dir / file).resolve() != (folder / file).resolve():
            shutil.copyfile(run_dir / file, folder / file)
    here = machine or machine_text()
    print(f"make_pretrained: {name} from {run_dir}", flush=True)
    entry = {
        "scenario": run.scenario.name,
        "scenario_sha256": scenario_sha256(config["scenario"]),
        "n_agents": run.scenario.n_agents,
        "targets_mode": run.scenario.targets.mode,
        "learner": run.learner,
        "seed": run.seed,
        "trained_commit": trained_commit or "unknown",
        "trained_machine": here,
        "wall_seconds": summary["wall_seconds"],
        "env_steps": summary["env_steps"],
        "model_env_steps": summary.get("model", {}).get("env_steps"),
        "versions": config.get("versions", {}),
        "settings": config["settings"],
        "files": {file: sha256_file(folder / file) for file in FILES},
        "evaluation": {
            "commit": git_head(),
            "machine": here,
            "episodes": episodes,
            "seed": run.seed,
            "rows": evaluation(load_run(folder), episodes, scenario_rules),
        },
    }
    path = root / "manifest.json"
    data = (
        json.loads(path.read_text())
        if path.is_file()
        else {"format": MANIFEST_FORMAT, "models": {}}
    )
    data["models"][name] = entry
    data["models"] = dict(sorted(data["models"].items()))
    path.write_text(json.dumps(data, indent=1) + "\n")
    return entry


def reevaluate(name: str, machine: str | None = None, root: Path | None = None) -> dict[str, Any]:
    """Evaluate the packed model ``name`` again (its entry's policies and episodes) and replace
    its manifest entry's ``evaluation``; returns the entry."""
    root = root or PACKAGE
    path = root / "manifest.json"
    data = json.loads(path.read_text())
    entry = data["models"][name]
    before = entry["evaluation"]
    borrowed = [r for r in before["rows"] if r["rule_from"] not in ("none", "run settings")]
    print(f"make_pretrained: {name} evaluated again", flush=True)
    entry["evaluation"] = {
        "commit": git_head(),
        "machine": machine or machine_text(),
        "episodes": before["episodes"],
        "seed": before["seed"],
        "rows": evaluation(load_run(root / name), before["episodes"], bool(borrowed)),
    }
    path.write_text(json.dumps(data, indent=1) + "\n")
    return entry


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", nargs="?", help="a finished run folder")
    p.add_argument("--name", help="the model's name (the scenario's, usually)")
    p.add_argument("--reevaluate", metavar="NAME", help="evaluate the packed model NAME again")
    p.add_argument("--trained-commit", help="the commit the run was trained at (default unknown)")
    p.add_argument("--machine", help="where it was trained and evaluated (default: this one)")
    p.add_argument("--episodes", type=int, default=200, help="evaluation plants (default 200)")
    p.add_argument("--root", type=Path, help="the models' folder (default fleet/pretrained)")
    p.add_argument(
        "--scenario-rules",
        action="store_true",
        help="for a run whose settings set no tie-break rules: evaluate the rule-aided policy "
        "too, with the shipped scenario's rules (where it sets none: fleet eval --tie-breaks)",
    )
    args = p.parse_args(argv)
    if args.reevaluate:
        reevaluate(args.reevaluate, args.machine, args.root)
        return 0
    if args.run_dir is None or args.name is None:
        p.error("RUN_DIR and --name are needed (or --reevaluate NAME)")
    make(
        args.run_dir,
        args.name,
        args.episodes,
        args.trained_commit,
        args.machine,
        args.root,
        args.scenario_rules,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
