"""``fleet eval``, ``fleet compare`` and ``fleet render``: commands on finished runs.

Registered in :func:`fleet.cli.build_parser` by :func:`add_run_parsers`. Errors are
:class:`fleet.errors.RunError` / :class:`fleet.cli.common.CliError`: one line on stderr, exit
code 2. The run of ``fleet eval`` and ``fleet render`` is a run folder or ``pretrained:NAME``, a
model shipped with fleet (:func:`fleet.pretrained.resolve_run_arg`), whose outputs go to
``runs/pretrained__NAME/`` by default, never into the installed package.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from fleet.cli.common import (
    LEARNERS,
    CliError,
    add_setting_options,
    check_writable,
    int_at_least,
    option_name,
    positive_int,
    seed_int,
)
from fleet.pretrained import resolve_run_arg
from fleet.settings import POLICY_OPTIONS, EvalSettings, TrainSettings, eval_rule, rule_problems

_non_negative_int = int_at_least(0)
#: the settings ``fleet eval`` options set (fields of ``EvalSettings``)
EVAL_OPTIONS = ("episodes", "n_envs", "oracle", *POLICY_OPTIONS)
#: the budget of each ``fleet compare`` run (fields of ``TrainSettings``, the scenario's unless
#: given) and how it evaluates each run (fields of ``EvalSettings``, ``--eval-episodes``)
COMPARE_BUDGET = ("steps", "episodes", "n_envs")
COMPARE_EVAL, COMPARE_RENAME = ("episodes", "oracle"), {"episodes": "--eval-episodes"}
#: the help of the RUN_DIR argument of ``fleet eval`` and ``fleet render``
RUN_HELP = "a finished run folder, or pretrained:NAME for a model shipped with fleet"


def _seeds(text: str) -> list[int]:
    """``5`` = seeds 0..4; ``0,3,7`` = exactly these."""
    try:
        if "," in text:
            seeds = [int(s) for s in text.split(",") if s.strip()]
        else:
            seeds = list(range(int(text)))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a count (5) or a list (0,3,7), got {text!r}"
        ) from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(
            f"need at least one seed, none negative or repeated: {text!r}"
        )
    return seeds


def _learners(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [n for n in names if n not in LEARNERS]
    if bad or not names or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"expected some of {', '.join(LEARNERS)}, comma-separated, each once, got {text!r}"
        )
    return names


def default_jobs() -> int:
    """The number of CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def add_run_parsers(sub) -> None:
    """Add ``eval``, ``compare`` and ``render`` to the ``fleet`` sub-command parsers."""
    _add_eval(sub)
    _add_compare(sub)
    _add_render(sub)


# ---------------------------------------------------------------------- eval
def _add_eval(sub) -> None:
    p = sub.add_parser(
        "eval",
        help="greedy evaluation of a trained run, with an oracle and intervals",
        description="Fly a run's greedy policy on unseen plants and print a table of outcome "
        "rates, return, path length, turns and energy with 95% bootstrap intervals, "
        "set against the oracle's shortest collision-free flights. Saved to "
        "RUN_DIR/eval/ (or --out).",
    )
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help=RUN_HELP)
    add_setting_options(p, EvalSettings, EVAL_OPTIONS)
    p.add_argument(
        "--seed",
        type=seed_int,
        help="seed of the evaluation plants (default: the run's seed, the same "
        "unseen plants as its own final evaluation)",
    )
    p.add_argument(
        "--scenario",
        type=Path,
        metavar="FILE",
        help="evaluate on another plant with the same number of UAVs",
    )
    p.add_argument(
        "--out",
        type=Path,
        help="output folder (default RUN_DIR/eval, or RUN_DIR/eval__<scenario> with --scenario; "
        "runs/pretrained__NAME/ for pretrained:NAME)",
    )
    p.add_argument(
        "--export",
        type=Path,
        metavar="TRAJ_JSON",
        help="also write every episode's scene and flights as JSON (see README)",
    )
    p.add_argument(
        "--view",
        action="store_true",
        help="also write OUT/view.html, a 3D replay of the first episodes (see fleet view)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing")
    p.set_defaults(func=cmd_eval)


def cmd_eval(args: argparse.Namespace) -> int:
    from fleet.envs.scenario import load_scenario
    from fleet.runs import evaluate_run, export_trajectories, load_run, write_eval
    from fleet.view import VIEW_EPISODES, write_result_view

    if args.export:
        check_writable(args.export, "--export", folder=False)
    if args.out:
        check_writable(args.out, "--out", folder=True)
    run_dir, pretrained = resolve_run_arg(args.run_dir)
    run = load_run(run_dir)
    scenario, label = run.scenario, run.scenario.name
    if args.scenario is not None:
        scenario = load_scenario(args.scenario)
        run.check_scenario(scenario.final, str(args.scenario))
        label = scenario.name
    rule = _flown_rule(run, args, scenario, label)
    seed = run.seed if args.seed is None else args.seed
    out = args.out or (
        output_home(run_dir, pretrained)
        / ("eval" if args.scenario is None else f"eval__{scenario.name}")
    )
    check_writable(out, "--out", folder=True)
    t0 = time.monotonic()
    keep = args.episodes if args.export else VIEW_EPISODES if args.view else 4
    result = evaluate_run(
        run,
        scenario,
        args.episodes,
        seed,
        n_envs=args.n_envs,
        oracle=args.oracle,
        keep=keep,
        rule=rule,
    )
    meta = {
        "run": str(args.run_dir),
        "scenario": scenario.name,
        "learner": run.learner,
        "train_seed": run.seed,
        "eval_seed": seed,
        "oracle": args.oracle,
        "policy": rule.label(),
        "greedy_rule": rule.to_json(),
        "uav_step": scenario.uavs.step,
    }
    title = f"{label} — {run.learner} policy of {args.run_dir.name} — {args.episodes} episodes"
    try:
        table = write_eval(out, result, meta, title, shared=scenario.targets.mode == "shared")
    except OSError as exc:
        raise CliError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    if args.export:
        try:
            export_trajectories(args.export, result, meta, scenario.final)
        except OSError as exc:
            raise CliError(
                f"--export {args.export}: cannot write there ({exc.strerror or exc})"
            ) from None
    if args.view:
        write_result_view(out / "view.html", result, scenario.final, meta, title)
    if not args.quiet:
        print(f"fleet eval: {title} ({time.monotonic() - t0:.0f} s)")
        print(table)
        print(
            f"saved: {out}/ (table.md, metrics.json, paths.png{', view.html' if args.view else ''})"
            + (f"; trajectories: {args.export}" if args.export else "")
        )
    return 0


def output_home(run_dir: Path, pretrained: str | None) -> Path:
    """Where a command's outputs go by default: the run folder, or ``runs/pretrained__NAME``
    for the pretrained model ``NAME`` (never the installed package)."""
    return Path("runs") / f"pretrained__{pretrained}" if pretrained else run_dir


def _flown_rule(run, args: argparse.Namespace, scenario, label: str):
    """The greedy rule a command flies (the run's, with the options of ``POLICY_OPTIONS``);
    a tie-break that could never apply on ``scenario`` is a one-line error."""
    rule = eval_rule(run.rule, vars(args))
    for key, text in rule_problems(rule, scenario):
        raise CliError(f"{option_name(EvalSettings, key)} {text} ({label})")
    return rule


# ---------------------------------------------------------------------- compare
def _add_compare(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="train and evaluate several learners over seeds, write a report",
        description="Train every (learner, seed) pair on SCENARIO (as fleet train does), "
        "evaluate each (as fleet eval does), and write a report folder: learning "
        "curves with 95% bootstrap bands, the final table with intervals over "
        "seeds, and report.md saying who wins on what. Started again with the same "
        "--out, it skips finished runs and resumes interrupted ones.",
    )
    p.add_argument(
        "scenario",
        type=Path,
        metavar="SCENARIO",
        help="scenario YAML file or shipped scenario name",
    )
    p.add_argument(
        "--learners",
        type=_learners,
        default="shared,independent",  # a text: argparse parses it with the type
        help=f"comma-separated, from {','.join(LEARNERS)} (default %(default)s)",
    )
    p.add_argument(
        "--seeds",
        type=_seeds,
        default="3",
        help="a count (5 = seeds 0..4) or a list (0,3,7); default %(default)s",
    )
    add_setting_options(p, TrainSettings, COMPARE_BUDGET, scenario_key="training")
    add_setting_options(p, EvalSettings, COMPARE_EVAL, rename=COMPARE_RENAME)
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=default_jobs(),
        help="runs at once (default: the cores, here %(default)s)",
    )
    p.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="local worker processes (default) or Ray tasks",
    )
    p.add_argument(
        "--address",
        help="Ray cluster address (e.g. ray://head:10001 or auto); "
        "default: start a local Ray with --jobs CPUs",
    )
    p.add_argument("--out", type=Path, help="report folder (default reports/<scenario>__<time>)")
    p.add_argument("--quiet", action="store_true", help="print nothing")
    p.set_defaults(func=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    from fleet.compare import CompareSpec, default_report_dir, import_ray, run_compare, write_report
    from fleet.envs.scenario import load_scenario
    from fleet.settings import resolve_settings

    if args.address and args.backend != "ray":
        raise CliError("--address needs --backend ray")
    if args.backend == "ray":
        import_ray()
    scenario = load_scenario(args.scenario)
    budget = {k: getattr(args, k) for k in COMPARE_BUDGET if getattr(args, k) is not None}
    for learner in args.learners:  # bad training settings fail here, before any work
        resolve_settings(scenario, {"learner": learner, **budget})
    spec = CompareSpec(
        scenario=scenario.model_dump(mode="json", exclude={"source"}),
        source=scenario.source,
        learners=args.learners,
        seeds=args.seeds,
        budget=budget,
        eval_episodes=args.eval_episodes,
        oracle=args.oracle,
    )
    out = args.out or default_report_dir(scenario)
    log = (lambda _msg: None) if args.quiet else (lambda msg: print(msg, flush=True))
    log(
        f"fleet compare: {scenario.name}, learners {', '.join(args.learners)} × seeds "
        f"{', '.join(map(str, args.seeds))} on {args.backend} ({args.jobs} at once) -> {out}"
    )
    t0 = time.monotonic()
    try:
        results = run_compare(
            spec, out, backend=args.backend, jobs=args.jobs, address=args.address, log=log
        )
    except KeyboardInterrupt:
        print(
            f"fleet compare: interrupted; run the same command with --out {out} to continue "
            "(finished runs are kept, the others resume from their checkpoints)",
            file=sys.stderr,
        )
        return 130
    command = _compare_command(args, out)
    write_report(spec, results, out, command, time.monotonic() - t0)
    if not args.quiet:
        print((out / "table.md").read_text(), end="")
        print(f"report: {out / 'report.md'} (learning_curves.png, table.md, results.json)")
    return 0


def _compare_command(args: argparse.Namespace, out: Path) -> str:
    """The command line that reproduces this compare (for the report)."""
    seeds = args.seeds
    seed_text = str(len(seeds)) if seeds == list(range(len(seeds))) else ",".join(map(str, seeds))
    parts = [
        "fleet",
        "compare",
        str(args.scenario),
        "--learners",
        ",".join(args.learners),
        "--seeds",
        seed_text,
    ]
    for name in COMPARE_BUDGET:
        if getattr(args, name) is not None:
            parts += [option_name(TrainSettings, name), str(getattr(args, name))]
    parts += [option_name(EvalSettings, "episodes", COMPARE_RENAME), str(args.eval_episodes)]
    parts += ["--jobs", str(args.jobs)]
    if not args.oracle:
        parts.append(option_name(EvalSettings, "oracle"))
    if args.backend != "local":
        parts += ["--backend", args.backend]
    if args.address:
        parts += ["--address", args.address]
    parts += ["--out", str(out)]
    return " ".join(shlex.quote(p) for p in parts)


# ---------------------------------------------------------------------- render
def _add_render(sub) -> None:
    p = sub.add_parser(
        "render",
        help="an animated 3D flight of a trained run (GIF or MP4)",
        description="Fly one greedy episode of a run's policy and animate it: the plant, "
        "targets, UAVs with trails, and a caption with step, battery and wind.",
    )
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help=RUN_HELP)
    p.add_argument(
        "--out",
        type=Path,
        help="picture to write: .gif, or .mp4 where ffmpeg exists (default RUN_DIR/flight.gif; "
        "runs/pretrained__NAME/flight.gif for pretrained:NAME)",
    )
    which = p.add_mutually_exclusive_group()
    which.add_argument(
        "--episode",
        type=_non_negative_int,
        default=0,
        help="evaluation episode K (the plant of fleet eval's episode K; default %(default)s)",
    )
    which.add_argument(
        "--seed",
        type=seed_int,
        help="reset the env with this seed instead (e.g. a seed from --export)",
    )
    p.add_argument(
        "--scenario",
        type=Path,
        metavar="FILE",
        help="fly another plant with the same number of UAVs",
    )
    p.add_argument(
        "--max-frames",
        type=positive_int,
        default=200,
        dest="max_frames",
        help="at most this many frames (default %(default)s; longer flights are sampled)",
    )
    p.add_argument(
        "--fps", type=positive_int, default=10, help="frames per second (default %(default)s)"
    )
    p.add_argument("--dpi", type=positive_int, default=80, help="resolution (default %(default)s)")
    add_setting_options(p, EvalSettings, POLICY_OPTIONS)
    p.add_argument("--quiet", action="store_true", help="print nothing")
    p.set_defaults(func=cmd_render)


def cmd_render(args: argparse.Namespace) -> int:
    from fleet.animate import animate, fly
    from fleet.envs.scenario import load_scenario
    from fleet.evaluate import eval_seed
    from fleet.runs import load_run

    run_dir, pretrained = resolve_run_arg(args.run_dir)
    run = load_run(run_dir)
    scenario, name = run.scenario.final, str(args.run_dir)
    if args.scenario is not None:
        scenario, name = load_scenario(args.scenario).final, str(args.scenario)
    run.check_scenario(scenario, name)
    seed = args.seed if args.seed is not None else eval_seed(run.seed, args.episode)
    out = args.out or output_home(run_dir, pretrained) / "flight.gif"
    t0 = time.monotonic()
    rule = _flown_rule(run, args, scenario, name)
    flight = fly(run.policy(rule, scenario), scenario, seed)
    title = f"{scenario.name} — {run.learner} — seed {seed}"
    frames = animate(flight, out, title, fps=args.fps, max_frames=args.max_frames, dpi=args.dpi)
    if not args.quiet:
        print(
            f"fleet render: {flight.steps} steps ({', '.join(flight.outcomes)}), {frames} "
            f"frames -> {out} ({time.monotonic() - t0:.0f} s)"
        )
    return 0
