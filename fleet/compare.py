"""``fleet compare``: train every (learner, seed) pair, evaluate each, report who wins.

Every run is an ordinary training run (:class:`fleet.train.Trainer`, the same as ``fleet train``)
followed by the same greedy evaluation as ``fleet eval``, in its own folder
``<report>/runs/<learner>__<seed>/``. Runs execute in parallel, either in local worker processes
(``backend="local"``: a ``ProcessPoolExecutor`` with the ``spawn`` context; ``jobs=1`` runs them
one after another in this process) or as Ray tasks (``backend="ray"``, on a cluster given by
``address`` or on a local Ray started with ``num_cpus=jobs``). A run depends only on its
(scenario, settings, seed), so both backends give the same numbers.

Started again on the same report folder, a compare skips the runs already finished (their
``summary.json`` exists; the evaluation is redone only if ``eval/metrics.json`` is missing),
resumes the runs that have a checkpoint but no summary, and starts the others afresh.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from fleet.envs.scenario import Scenario
from fleet.run_io import RunError, atomic_write_bytes

COMPARE_FILE = "compare.json"
RAY_HINT = 'the Ray backend needs Ray: pip install "fleet-inspect[ray]" (or: pip install ray)'


def default_report_dir(scenario: Scenario, root: Path = Path("reports")) -> Path:
    return root / f"{scenario.name}__{datetime.now().strftime('%Y%m%d-%H%M%S')}"


@dataclass(frozen=True)
class RunJob:
    """Everything a worker needs for one run (plain data: it crosses process boundaries)."""

    learner: str
    seed: int
    scenario: dict[str, Any]
    source: str
    budget: dict[str, Any]
    out: str
    eval_episodes: int
    oracle: bool
    train: bool  # False: the run is finished, only its evaluation is missing

    @property
    def name(self) -> str:
        return run_name(self.learner, self.seed)


def run_name(learner: str, seed: int) -> str:
    return f"{learner}__{seed}"


# ---------------------------------------------------------------------- one run (worker side)
def run_job(job: RunJob) -> dict[str, Any]:
    """Train (or resume) one run, evaluate it, and return its result (see :func:`read_result`).

    Runs in a worker process or a Ray task: it sets torch to one thread and builds everything
    from the plain data in ``job``.
    """
    import torch

    torch.set_num_threads(1)
    from fleet.envs.scenario import scenario_from_dict
    from fleet.runs import evaluate_run, load_run, write_eval
    from fleet.settings import resolve_settings
    from fleet.train import Trainer, seed_everything

    t0 = time.monotonic()
    scenario = scenario_from_dict(job.scenario, source=job.source)
    out = Path(job.out)
    if job.train:
        overrides = {"learner": job.learner, "seed": job.seed, "eval_episodes": 0, **job.budget}
        settings = resolve_settings(scenario, overrides)
        resume = (out / "checkpoint.pt").exists()
        if not resume and out.exists():  # killed before its first checkpoint: start afresh
            shutil.rmtree(out)
        seed_everything(settings.seed)  # a resumed run takes its checkpoint's RNG states
        Trainer(scenario, settings, out, resume=resume, quiet=True).run()
    run = load_run(out)
    result = evaluate_run(run, episodes=job.eval_episodes, oracle=job.oracle, keep=4)
    meta = {
        "run": str(out),
        "scenario": scenario.name,
        "learner": job.learner,
        "seed": job.seed,
        "eval_seed": job.seed,
        "oracle": job.oracle,
        "policy": run.rule.label(),
    }
    write_eval(
        out / "eval",
        result,
        meta,
        f"{scenario.name} — {job.learner} — seed {job.seed}",
        shared=scenario.targets.mode == "shared",
    )
    res = read_result(out)
    res["seconds"] = round(time.monotonic() - t0, 1)
    return res


def read_result(out: Path) -> dict[str, Any]:
    """A finished run's numbers: its summary, learning curve rows and evaluation metrics."""
    summary = json.loads((out / "summary.json").read_text())
    evaluation = json.loads((out / "eval" / "metrics.json").read_text())
    rows = []
    for line in (out / "metrics.jsonl").read_text().splitlines():
        r = json.loads(line)
        rows.append({k: r[k] for k in ("episode", "env_steps", "return_sum", "success")})
    return {
        "learner": summary["learner"],
        "seed": summary["seed"],
        "summary": summary,
        "metrics": evaluation["metrics"],
        "policy": evaluation.get("policy"),  # the greedy policy that flew the evaluation
        "curve": rows,
    }


def _init_worker(compare_pid: int) -> None:
    os.environ.setdefault("MPLBACKEND", "Agg")
    _exit_with_parent(compare_pid)
    import torch

    torch.set_num_threads(1)


def _exit_with_parent(parent: int, every_s: float = 1.0) -> None:
    """Stop this worker once the compare ``parent`` that started it is gone (killed, even by
    SIGKILL, perhaps before this worker got here): a worker left alone would go on training into
    the report folder, beside the runs of the compare started again there. Its run loses at
    most the steps since its last checkpoint."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every_s)
        os._exit(3)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


# ---------------------------------------------------------------------- backends
Done = Callable[[RunJob, dict[str, Any] | None, BaseException | None], None]


def run_local(jobs: Sequence[RunJob], n_jobs: int, on_done: Done) -> None:
    """Run ``jobs`` in up to ``n_jobs`` spawned worker processes (in this one when 1)."""
    if n_jobs <= 1 or len(jobs) <= 1:
        for job in jobs:
            try:
                res = run_job(job)
            except Exception as exc:
                on_done(job, None, exc)
            else:
                on_done(job, res, None)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=min(n_jobs, len(jobs)),
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(os.getpid(),),
    ) as pool:
        futures = {pool.submit(run_job, job): job for job in jobs}
        for fut in as_completed(futures):
            exc = fut.exception()
            on_done(futures[fut], None if exc else fut.result(), exc)


def import_ray():
    """The ``ray`` module, or :class:`RunError` with the line that says how to install it."""
    try:
        import ray
    except ImportError:
        raise RunError(RAY_HINT) from None
    return ray


def run_ray(jobs: Sequence[RunJob], n_jobs: int, on_done: Done, address: str | None) -> None:
    """Submit each job as a Ray task (one CPU each); a local Ray is started when no cluster
    ``address`` is given (and stopped at the end)."""
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=n_jobs, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_job)
        refs = {task.remote(job): job for job in jobs}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    res = ray.get(ref)
                except Exception as exc:  # a RayTaskError wraps the worker's exception
                    on_done(refs[ref], None, getattr(exc, "cause", None) or exc)
                else:
                    on_done(refs[ref], res, None)
    finally:
        if started:
            ray.shutdown()


# ---------------------------------------------------------------------- the compare
@dataclass
class CompareSpec:
    """What a compare folder holds (``compare.json``); a rerun must match it."""

    scenario: dict[str, Any]
    source: str
    learners: list[str]
    seeds: list[int]
    budget: dict[str, Any]
    eval_episodes: int
    oracle: bool

    def key(self) -> dict[str, Any]:
        """The part that must not change between a compare and its rerun."""
        return {
            "scenario": self.scenario,
            "budget": self.budget,
            "eval_episodes": self.eval_episodes,
            "oracle": self.oracle,
        }


def plan(spec: CompareSpec, out: Path) -> tuple[list[RunJob], list[str]]:
    """The jobs still to do, and the names of the runs already done (skipped)."""
    jobs, skipped = [], []
    for learner in spec.learners:
        for seed in spec.seeds:
            run_dir = out / "runs" / run_name(learner, seed)
            finished = (run_dir / "summary.json").exists() and (run_dir / "model.pt").exists()
            if finished and (run_dir / "eval" / "metrics.json").exists():
                skipped.append(run_name(learner, seed))
                continue
            jobs.append(
                RunJob(
                    learner,
                    seed,
                    spec.scenario,
                    spec.source,
                    spec.budget,
                    str(run_dir),
                    spec.eval_episodes,
                    spec.oracle,
                    not finished,
                )
            )
    return jobs, skipped


def check_folder(spec: CompareSpec, out: Path) -> None:
    """Refuse a folder that holds a compare with other settings (one line)."""
    path = out / COMPARE_FILE
    if out.exists() and not out.is_dir():
        raise RunError(f"{out}: exists and is not a folder")
    if not path.exists():
        return
    try:
        old = json.loads(path.read_text())
    except json.JSONDecodeError:
        raise RunError(f"{path}: unreadable (not JSON)") from None
    new = spec.key()
    for key in new:
        if key == "scenario":  # tolerant of scenario keys a newer fleet added
            where = _first_difference(old.get(key), new[key], key)
        else:
            where = None if old.get(key) == new[key] else key
        if where is not None:
            raise RunError(
                f"{out}: holds a compare with another {where.replace('_', ' ')}; use another --out"
            )


def _first_difference(old: Any, new: Any, path: str) -> str | None:
    """Dotted path of the first value that differs (keys only one side has are skipped: a newer
    fleet may add scenario keys with defaults), None when they agree."""
    if isinstance(old, dict) and isinstance(new, dict):
        for k in old.keys() & new.keys():
            where = _first_difference(old[k], new[k], f"{path}.{k}")
            if where is not None:
                return where
        return None
    return None if old == new else path


def run_compare(
    spec: CompareSpec,
    out: Path,
    backend: str = "local",
    jobs: int = 1,
    address: str | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, dict[str, Any]]:
    """Run what is left of ``spec`` in ``out`` and return every run's result by name."""
    if backend == "ray":
        import_ray()  # fail before any work when Ray is missing
    check_folder(spec, out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / COMPARE_FILE, json.dumps(asdict(spec), indent=1).encode())
    todo, skipped = plan(spec, out)
    total = len(todo) + len(skipped)
    if skipped:
        log(
            f"skipping {len(skipped)} finished run{'s' if len(skipped) > 1 else ''}: "
            f"{', '.join(skipped)}"
        )
    failures: list[tuple[RunJob, BaseException]] = []
    results: dict[str, dict[str, Any]] = {}
    count = [len(skipped)]

    def on_done(job: RunJob, res: dict[str, Any] | None, exc: BaseException | None) -> None:
        count[0] += 1
        if exc is not None:
            failures.append((job, exc))
            log(f"[{count[0]}/{total}] {job.name}: FAILED ({type(exc).__name__}: {exc})")
            return
        results[job.name] = res
        m = res["metrics"]
        log(
            f"[{count[0]}/{total}] {job.name}: reached {100 * m['reached_rate']['value']:.1f}%, "
            f"crashed {100 * m['crashed_rate']['value']:.1f}%, return/UAV "
            f"{m['mean_return']['value']:.1f} ({res['seconds']:.0f} s)"
        )

    if todo:
        if backend == "ray":
            run_ray(todo, jobs, on_done, address)
        else:
            run_local(todo, jobs, on_done)
    if failures:
        job, exc = failures[0]
        more = f" (and {len(failures) - 1} more)" if len(failures) > 1 else ""
        raise RunError(f"run {job.name} failed{more}: {exc}; start the compare again to retry")
    for name in skipped:  # the runs finished before: read back from their folders
        results[name] = read_result(out / "runs" / name)
    order = [run_name(lr, s) for lr in spec.learners for s in spec.seeds]
    return {name: results[name] for name in order}


def write_report(
    spec: CompareSpec,
    results: dict[str, dict[str, Any]],
    out: Path,
    command: str,
    wall_seconds: float,
) -> dict[str, Any]:
    """``report.md``, ``learning_curves.png``, ``table.md`` and ``results.json`` in ``out``."""
    from fleet.evaluate import METRICS
    from fleet.report import compare_table, learning_curves, over_seeds, verdicts

    name = spec.scenario.get("name", "scenario")
    shared = spec.scenario.get("targets", {}).get("mode") == "shared"
    by_learner = {}
    for learner in spec.learners:
        runs = [results[run_name(learner, s)] for s in spec.seeds]
        by_learner[learner] = {  # a run an older fleet evaluated lacks the newer metrics
            key: over_seeds([r["metrics"].get(key, {}).get("value") for r in runs])
            for key in METRICS
        }
    x_key = (
        "episodes"
        if spec.budget.get("episodes") and not spec.budget.get("steps")
        else ("env_steps")
    )
    window = max(1, min(100, min(len(r["curve"]) for r in results.values()) // 5 or 1))
    curves = {
        lr: [
            [{**row, "episodes": row["episode"]} for row in results[run_name(lr, s)]["curve"]]
            for s in spec.seeds
        ]
        for lr in spec.learners
    }
    learning_curves(
        curves,
        out / "learning_curves.png",
        f"{name}: {' vs '.join(spec.learners)}, {len(spec.seeds)} seeds",
        x_key=x_key,
        window=window,
    )
    table = compare_table(by_learner, shared)
    lines = verdicts(by_learner, shared)
    atomic_write_bytes(out / "table.md", (table + "\n").encode())
    payload = {
        "scenario": name,
        "learners": spec.learners,
        "seeds": spec.seeds,
        "budget": spec.budget,
        "eval_episodes": spec.eval_episodes,
        "over_seeds": {
            lr: {k: m.to_json() for k, m in ms.items()} for lr, ms in by_learner.items()
        },
        "runs": {
            n: {
                "metrics": {k: v["value"] for k, v in r["metrics"].items()},
                "summary": r["summary"],
            }
            for n, r in results.items()
        },
    }
    atomic_write_bytes(out / "results.json", json.dumps(payload, indent=1).encode())
    atomic_write_bytes(
        out / "report.md",
        _report_md(spec, results, table, lines, command, wall_seconds, window).encode(),
    )
    return payload


def _runs_table(results: dict[str, dict[str, Any]]) -> list[str]:
    """One row per run: how its flights ended, how it flew against the oracle, when its
    validations first met the quality bar (time to quality) and how long it trained."""
    rows = [
        "| run | reached | crashed | battery | return/UAV | length / oracle | turns / oracle "
        "| length / oracle, same point | time to quality (steps, s) | env steps | episodes "
        "| train s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for run, r in results.items():
        m, s = {k: v["value"] for k, v in r["metrics"].items()}, r["summary"]
        rates = " | ".join(
            f"{100 * m[k]:.1f}%" for k in ("reached_rate", "crashed_rate", "battery_rate")
        )
        keys = ("length_ratio", "turns_ratio", "point_length_ratio")
        ratios = " | ".join(_ratio(m.get(k)) for k in keys)
        rows.append(
            f"| {run} | {rates} | {m['mean_return']:.1f} | {ratios} | {_quality(s)} | "
            f"{s['env_steps']} | {s['episodes']} | {s['wall_seconds']:.0f} |"
        )
    return rows


def _ratio(value: float | None) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.2f}×"


def _quality(summary: dict[str, Any]) -> str:
    """A run's time to quality, "never" when no validation met the bar, "-" without any."""
    q = summary.get("time_to_quality") or {}
    if q.get("env_steps") is not None:
        return f"{q['env_steps']:,}, {q['wall_seconds']:.0f}"
    return "never" if summary.get("validations") else "-"


def _report_md(
    spec: CompareSpec,
    results: dict[str, dict[str, Any]],
    table: str,
    lines: list[str],
    command: str,
    wall: float,
    window: int,
) -> str:
    name = spec.scenario.get("name", "scenario")
    budget = ", ".join(f"{k} {v}" for k, v in spec.budget.items() if v) or "the scenario's"
    n = len(spec.seeds)
    wins = sum("wins" in ln for ln in lines)
    ties = sum("a tie" in ln for ln in lines)
    undecided = sum("not decided" in ln for ln in lines)
    head = (
        f"Of {len(lines)} metrics where higher or lower is better: {wins} with a clear winner, "
        f"{len(lines) - wins - ties - undecided} with overlapping intervals (no clear winner), "
        f"{ties} tied"
        + (f", {undecided} not decided (one seed: no interval over seeds)." if undecided else ".")
        if lines
        else "Nothing to compare (one learner)."
    )
    runs = _runs_table(results)
    policy = " / ".join(sorted({str(r.get("policy") or "?") for r in results.values()}))
    return f"""# {name}: {" vs ".join(spec.learners)}

Command: `{command}`

Budget per run: {budget}; seeds {", ".join(map(str, spec.seeds))}; greedy evaluation on
{spec.eval_episodes} unseen plants per run, policy: {policy}. Wall time of this invocation:
{wall:.0f} s.

![learning curves](learning_curves.png)

Learning curves: the moving average over {window} episodes of each run, interpolated to a common
grid, averaged over the seeds; the band is a 95% bootstrap confidence band over seeds.

## Final evaluation

Mean over {n} seed{"s" if n > 1 else ""} [95% bootstrap interval over seeds]. Rates are per UAV;
"first leg" is each UAV's flight to its first inspected target, set against the oracle's
shortest collision-free flight to its nearest target, and ("same point") to the point it
inspected (ratios of sums; 1.00× is the limit).
{
        'With so few seeds the intervals are rough: read overlaps as "not shown to differ".'
        if n < 5
        else ""
    }

{table}

## Who wins on what

{head}

{chr(10).join(lines) if lines else "-"}

## Runs

{chr(10).join(runs)}
"""
