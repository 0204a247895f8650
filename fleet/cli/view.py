"""``fleet view``: an interactive 3D replay of flights, one self-contained HTML file.

Registered in :func:`fleet.cli.build_parser` by :func:`add_view_parser`. The source is a
trajectory export (``fleet eval RUN --export traj.json``) or a run (a run folder or
``pretrained:NAME``), whose greedy policy is then flown on its evaluation plants first.
Errors are one line on stderr, exit code 2.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from fleet.cli.common import CliError, check_writable, int_at_least, seed_int

#: episodes a view of a run flies when --episodes is not given
RUN_EPISODES = 10


def add_view_parser(sub) -> None:
    p = sub.add_parser(
        "view",
        help="an interactive 3D replay of flights in the browser (one offline HTML file)",
        description="Write one self-contained HTML file that replays flights in 3D: the plant, "
        "the points (coloured once inspected), every UAV's trail, marker, assigned point, "
        "battery and outcome, the wind, a time slider and pickers. It opens from disk, with "
        "no network. SOURCE is a trajectory export (fleet eval RUN --export traj.json) or a "
        "run folder / pretrained:NAME, whose greedy policy is flown on its evaluation plants.",
    )
    p.add_argument(
        "source",
        metavar="RUN_DIR|TRAJ_JSON",
        help="a trajectory export (.json), a finished run folder, or pretrained:NAME",
    )
    p.add_argument(
        "--episodes",
        type=int_at_least(1),
        metavar="N",
        help=f"show the first N episodes (default: all of an export; {RUN_EPISODES} flown "
        "for a run)",
    )
    p.add_argument(
        "--seed",
        type=seed_int,
        help="a run's evaluation seed (default: the run's seed, its own evaluation plants)",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="FILE.html",
        help="where to write the page (default: TRAJ_JSON with .html; RUN_DIR/view.html; "
        "runs/pretrained__NAME/view.html)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing")
    p.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    from fleet.trajectory import validate_export
    from fleet.view import TrajectoryError, ViewError, load_export, write_view

    t0 = time.monotonic()
    source, out = str(args.source), args.out
    try:
        if _is_export(source):
            out = args.out or Path(source).with_suffix(".html")
            check_writable(out, "--out", folder=False)
            export = load_export(Path(source))
        else:
            data, out = _fly(source, args)
            export = validate_export(data, source)
        size = write_view(out, export, args.episodes)
    except (ViewError, TrajectoryError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    if not args.quiet:
        n = min(len(export.episodes), args.episodes or len(export.episodes))
        print(
            f"fleet view: {out} ({size / 1e6:.2f} MB, {n} episode{'s' if n != 1 else ''}, "
            f"{time.monotonic() - t0:.1f} s); open it in a browser"
        )
    return 0


def _is_export(source: str) -> bool:
    """A file (or a name ending in .json) is an export; anything else names a run."""
    path = Path(source)
    return path.is_file() or (path.suffix.lower() == ".json" and not path.is_dir())


def _fly(source: str, args: argparse.Namespace) -> tuple[dict, Path]:
    """The export of a run's greedy flights on its evaluation plants, and the default page."""
    from fleet.pretrained import resolve_run_arg
    from fleet.runs import evaluate_run, load_run, trajectories

    run_dir, pretrained = resolve_run_arg(source)
    home = Path("runs") / f"pretrained__{pretrained}" if pretrained else run_dir
    out = args.out or home / "view.html"
    check_writable(out, "--out", folder=False)
    run = load_run(run_dir)
    n = args.episodes or RUN_EPISODES
    seed = run.seed if args.seed is None else args.seed
    result = evaluate_run(run, episodes=n, seed=seed, oracle=False, keep=n)
    meta = {
        "run": source,
        "scenario": run.scenario.name,
        "learner": run.learner,
        "train_seed": run.seed,
        "eval_seed": seed,
        "policy": run.rule.label(),
        "uav_step": run.scenario.final.uavs.step,
    }
    return trajectories(result, meta, run.scenario.final), out
