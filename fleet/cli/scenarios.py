"""``fleet scenarios``: what plants are there, is a plant file right, what does it look like.

- ``fleet scenarios list``: the shipped scenarios (the package data of ``fleet.scenarios``, the
  repository's ``scenarios/`` folder, see :func:`fleet.envs.scenario.shipped_scenarios`) and
  the registered layout generators and wind models (built-ins and installed entry points);
- ``fleet scenarios validate FILE``: every error in FILE (a path, or a shipped scenario's name
  as everywhere a scenario is asked for: :func:`fleet.envs.scenario.scenario_path`), one per
  line as ``file: key: problem`` (exit 2 if any): the schema, the cross checks, each curriculum
  stage, the plugins (found, importable, params accepted) and the ``training:`` section,
  through the same checks as ``fleet train`` (:func:`fleet.envs.scenario.scenario_errors`,
  :func:`fleet.settings.settings_errors`), then a trial episode (the layout is certified
  solvable, the plugins' results have the right shapes);
- ``fleet scenarios show FILE --out plant.png [--seed S]``: a picture of one episode's layout
  (FILE a path or a shipped scenario's name) with the UAVs' starts (green) and the targets
  (stars).

Registered in :func:`fleet.cli.build_parser` by :func:`add_scenarios_parser`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from fleet.cli.common import EXIT_USAGE, CliError, seed_int
from fleet.envs.scenario import (
    SCENARIO_PACKAGE,
    ScenarioError,
    read_scenario_file,
    read_yaml,
    scenario_errors,
    scenario_path,
    shipped_scenarios,
)
from fleet.envs.yaml_safe import YamlError


def add_scenarios_parser(subparsers: Any) -> None:
    """Add ``fleet scenarios list | validate | show`` to the CLI's ``subparsers``."""
    p = subparsers.add_parser(
        "scenarios",
        help="list, validate and draw plant scenario files",
        description="List the shipped scenarios and installed plugins, validate a scenario "
        "file, or draw one episode of it.",
    )
    sub = p.add_subparsers(dest="scenarios_command", metavar="ACTION", parser_class=type(p))
    p.set_defaults(func=lambda args: _usage(p))

    ls = sub.add_parser(
        "list",
        help="shipped scenarios and registered layout / wind plugins",
        description="The shipped scenarios (by name: any scenario argument takes one), then "
        "the layout generators (entry points 'fleet.layouts') and wind models ('fleet.wind').",
    )
    ls.set_defaults(func=cmd_list)

    val = sub.add_parser(
        "validate",
        help="every error in a scenario file (exit 2 if any)",
        description="Print every error in FILE, one per line as 'file: key: problem', and exit "
        "with code 2 if there is any. Checks the schema, the cross checks, each curriculum "
        "stage, the plugins and the training: section (everything fleet train checks), then "
        "builds a trial episode of each stage.",
    )
    val.add_argument("file", type=Path, help="scenario YAML file or shipped scenario name")
    val.add_argument(
        "--seed", type=seed_int, default=0, help="seed of the trial episode (default 0)"
    )
    val.set_defaults(func=cmd_validate)

    show = sub.add_parser(
        "show",
        help="draw one episode's layout to a PNG",
        description="Draw the layout of one episode of FILE (obstacles, UAV starts in green, "
        "targets as stars) to a picture.",
    )
    show.add_argument("file", type=Path, help="scenario YAML file or shipped scenario name")
    show.add_argument("--out", type=Path, help="picture file (default: <scenario name>.png)")
    show.add_argument("--seed", type=seed_int, default=0, help="seed of the episode (default 0)")
    show.add_argument("--stage", type=int, help="curriculum stage to draw (default: the file)")
    show.set_defaults(func=cmd_show)


def _usage(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return EXIT_USAGE


# ---------------------------------------------------------------- list
def _summary(path: Path) -> tuple[str, str, str]:
    """(name, UAVs, description) of a scenario file, read without validating it."""
    try:
        data = read_yaml(path)
    except YamlError:
        return path.stem, "?", "(unreadable)"
    if not isinstance(data, dict):
        return path.stem, "?", "(not a mapping)"
    count = (data.get("uavs") or {}).get("count", 1) if isinstance(data.get("uavs"), dict) else 1
    return (
        str(data.get("name", path.stem)),
        f"{count} UAV{'s' if count != 1 else ''}",
        str(data.get("description", "")),
    )


def _table(rows: list[tuple[str, ...]]) -> list[str]:
    if not rows:
        return []
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return [
        "  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)) + "  " + r[-1]
        for r in rows
    ]


def cmd_list(args: argparse.Namespace) -> int:
    from fleet.envs.plugins import LAYOUT_GROUP, WIND_GROUP, registry

    files = list(shipped_scenarios().values())
    if files:
        lines = [f"scenarios (shipped, package {SCENARIO_PACKAGE} at {files[0].parent}):"]
        lines += _table(
            [(name, uavs, p.name, desc) for p in files for name, uavs, desc in [_summary(p)]]
        )
    else:
        lines = [f"scenarios: none (no *.yaml in the package {SCENARIO_PACKAGE})"]
    for title, kind, group in (
        ("layouts", "layout", LAYOUT_GROUP),
        ("wind models", "wind", WIND_GROUP),
    ):
        lines.append(f"{title} (built-in and entry points '{group}'; or module:attr in a file):")
        lines += _table([(i.name, i.target, i.origin) for i in registry(kind).values()])
    print("\n".join(lines))
    return 0


# ---------------------------------------------------------------- validate
def file_errors(path: Path, seed: int = 0) -> list[ScenarioError]:
    """Every error of the scenario file ``path`` (or shipped scenario name; see the module
    docstring); empty if none."""
    from fleet.envs.plugins import dry_run
    from fleet.envs.scenario import scenario_from_dict
    from fleet.settings import fit_errors, settings_errors

    try:
        path = Path(scenario_path(path))
        data = read_scenario_file(path)
    except ScenarioError as err:
        return [err]
    errors = scenario_errors(data, source=str(path))
    if isinstance(data, dict):
        errors += settings_errors(data.get("training", {}), str(path))
    if errors:
        return errors
    scenario = scenario_from_dict(data, source=str(path))
    return fit_errors(scenario) or dry_run(scenario, seed=seed)


def cmd_validate(args: argparse.Namespace) -> int:
    errors = file_errors(args.file, args.seed)
    for err in errors:
        print(err)
    if errors:
        return EXIT_USAGE
    from fleet.envs.scenario import load_scenario

    scn = load_scenario(args.file)
    stages = len(scn.curriculum.stages)
    print(
        f"{args.file}: ok ({scn.name}: {scn.n_agents} UAV{'s' if scn.n_agents > 1 else ''}, "
        f"layout '{scn.layout.plugin}', wind '{scn.wind.model}'"
        + (f", {stages} curriculum stages" if stages else "")
        + ")"
    )
    return 0


# ---------------------------------------------------------------- show
def cmd_show(args: argparse.Namespace) -> int:
    from fleet.envs import InspectionEnv
    from fleet.envs.render import figure_of_scene
    from fleet.envs.scenario import load_scenario

    scn = load_scenario(args.file)
    if args.stage is not None and not 0 <= args.stage < len(scn.curriculum.stages):
        raise CliError(
            f"--stage {args.stage}: {scn.name} has {len(scn.curriculum.stages)} curriculum stages"
        )
    out = args.out or Path(f"{scn.name}.png")
    env = InspectionEnv(scn, stage=args.stage)
    env.reset(seed=args.seed)
    scene = env.scene()
    stage = f", stage {args.stage}" if args.stage is not None else ""
    title = (
        f"{scn.name} (seed {args.seed}{stage}): {scn.n_agents} UAV starts, "
        f"{len(scene['targets'])} target{'s' if len(scene['targets']) > 1 else ''}"
    )
    fig = figure_of_scene(scene, title=title)
    try:
        fig.savefig(out, dpi=120)
    except (ValueError, OSError) as exc:
        raise CliError(f"--out {out}: cannot write the picture ({exc})") from None
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    env.close()
    print(f"{out}: {scn.name}, seed {args.seed}{stage}")
    return 0
