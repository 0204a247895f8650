"""``fleet compare``: the report, skipping and resuming runs, and the Ray backend.

One compare of 2 learners x 2 seeds on ``tests/data/runs_tiny.yaml`` (300 steps per run, 4
evaluation episodes, 2 worker processes) is shared by the module.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from pathlib import Path

import pytest
from conftest import fails_with_one_line

from fleet.cli import main

DATA = Path(__file__).resolve().parent / "data"
TINY = DATA / "runs_tiny.yaml"
BASE = [
    "compare",
    str(TINY),
    "--learners",
    "shared,independent",
    "--steps",
    "300",
    "--eval-episodes",
    "4",
    "--jobs",
    "2",
    "--quiet",
]
RUNS = ("shared__0", "shared__1", "independent__0", "independent__1")


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("compare") / "report"
    assert main([*BASE, "--seeds", "2", "--out", str(out)]) == 0
    return out


def _metrics(out: Path) -> dict[str, dict]:
    return {
        name: r["metrics"]
        for name, r in json.loads((out / "results.json").read_text())["runs"].items()
    }


def _stamps(out: Path) -> dict[str, tuple[int, int]]:
    return {
        name: (
            (out / "runs" / name / "summary.json").stat().st_mtime_ns,
            (out / "runs" / name / "eval" / "metrics.json").stat().st_mtime_ns,
        )
        for name in RUNS
    }


@pytest.mark.slow
def test_compare_writes_the_report(report):
    for name in ("report.md", "table.md", "results.json", "learning_curves.png", "compare.json"):
        assert (report / name).is_file(), name
    png = (report / "learning_curves.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    for name in RUNS:
        run = report / "runs" / name
        for f in ("summary.json", "model.pt", "metrics.jsonl", "eval/metrics.json"):
            assert (run / f).is_file(), f"{name}/{f}"
    text = (report / "report.md").read_text()
    assert "shared" in text and "independent" in text
    assert "overlap" in text or "wins" in text
    assert "![learning curves](learning_curves.png)" in text
    table = (report / "table.md").read_text()
    assert "| metric | shared | independent |" in table
    assert table.count("[") >= 10  # value [low, high] per learner and metric
    results = json.loads((report / "results.json").read_text())
    assert sorted(results["runs"]) == sorted(RUNS)
    for name, run in results["runs"].items():
        m = run["metrics"]
        total = sum(m[f"{k}_rate"] for k in ("reached", "crashed", "battery", "timeout"))
        assert total == pytest.approx(1.0), name
        assert run["summary"]["env_steps"] == 300
    for learner in ("shared", "independent"):
        over = results["over_seeds"][learner]["reached_rate"]
        assert over["low"] <= over["value"] <= over["high"]
    assert "| time to quality (steps, s) |" in text
    for name, run in results["runs"].items():  # the runs table: one row per run, its own numbers
        m, s = run["metrics"], run["summary"]
        row = next(ln for ln in text.splitlines() if ln.startswith(f"| {name} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1:4] == [
            f"{100 * m[k]:.1f}%" for k in ("reached_rate", "crashed_rate", "battery_rate")
        ]
        q = s["time_to_quality"]
        when = "never" if q["env_steps"] is None else f"{q['env_steps']:,}, {q['wall_seconds']:.0f}"
        point = m["point_length_ratio"]  # the first leg against the oracle to the same point
        assert cells[7] == ("-" if point is None else f"{point:.2f}×")
        assert cells[8] == (when if s["validations"] else "-")
        assert cells[-3:] == [str(s["env_steps"]), str(s["episodes"]), f"{s['wall_seconds']:.0f}"]


@pytest.mark.slow
def test_compare_takes_the_value_decomposition_learners(tmp_path):
    """``--learners vdn,qmix``: each trains, is evaluated and has its column."""
    out = tmp_path / "report"
    argv = [
        "compare",
        str(TINY),
        "--learners",
        "vdn,qmix",
        "--steps",
        "300",
        "--eval-episodes",
        "4",
        "--jobs",
        "1",
        "--seeds",
        "1",
        "--quiet",
        "--out",
        str(out),
    ]  # in this process
    assert main(argv) == 0
    table = (out / "table.md").read_text()
    assert "| metric | vdn | qmix |" in table
    results = json.loads((out / "results.json").read_text())
    assert sorted(results["runs"]) == ["qmix__0", "vdn__0"]
    for name, run in results["runs"].items():
        assert run["summary"]["learner"] == name.split("__")[0]
        assert run["summary"]["env_steps"] == 300
    report = (out / "report.md").read_text()
    assert "vdn" in report and "qmix" in report


@pytest.mark.slow
def test_rerun_skips_finished_runs(report, capsys):
    before, metrics = _stamps(report), _metrics(report)
    assert main([*BASE[:-1], "--seeds", "2", "--out", str(report)]) == 0
    assert "skipping 4 finished runs" in capsys.readouterr().out
    assert _stamps(report) == before
    assert _metrics(report) == metrics


@pytest.mark.slow
def test_rerun_resumes_a_run_without_summary(report):
    """A run killed after its last checkpoint: no summary; the rerun resumes it."""
    metrics = _metrics(report)
    stamps = _stamps(report)
    run = report / "runs" / "independent__1"
    (run / "summary.json").unlink()
    (run / "eval" / "metrics.json").unlink()
    assert (run / "checkpoint.pt").is_file()
    assert main([*BASE, "--seeds", "2", "--out", str(report)]) == 0
    assert (run / "summary.json").is_file()
    after = _stamps(report)
    for name in RUNS:
        if name != "independent__1":
            assert after[name] == stamps[name], name
    assert _metrics(report) == metrics  # the resumed run ends where it was


@pytest.mark.slow
def test_rerun_with_another_budget_is_refused(report, capsys):
    fails_with_one_line(
        [*BASE[:4], "--steps", "400", "--seeds", "2", "--out", str(report)],
        capsys,
        str(report),
        "budget",
    )


@pytest.mark.slow
def test_ray_backend_gives_the_same_numbers(report, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    assert main([*BASE, "--seeds", "1", "--backend", "ray", "--out", str(out)]) == 0
    local, ray = _metrics(report), _metrics(out)
    assert sorted(ray) == ["independent__0", "shared__0"]
    for name in ray:
        assert ray[name] == local[name], name


def test_ray_backend_without_ray(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    out = tmp_path / "r"
    line = fails_with_one_line(
        [*BASE, "--seeds", "1", "--backend", "ray", "--out", str(out)],
        capsys,
        "pip install",
        "fleet-inspect[ray]",
    )
    assert "Ray" in line
    assert not out.exists()


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--learners", "shared,foo"),
        ("--learners", ""),
        ("--seeds", "0"),
        ("--seeds", "1,1"),
        ("--jobs", "0"),
        ("--backend", "slurm"),
    ],
)
def test_bad_options(tmp_path, capsys, option, value):
    fails_with_one_line(
        ["compare", str(TINY), option, value, "--out", str(tmp_path / "r")], capsys, option
    )
    assert not (tmp_path / "r").exists()


def test_address_needs_the_ray_backend(tmp_path, capsys):
    fails_with_one_line(
        ["compare", str(TINY), "--address", "auto", "--out", str(tmp_path / "r")],
        capsys,
        "--address",
    )


def test_missing_scenario(tmp_path, capsys):
    fails_with_one_line(["compare", str(tmp_path / "nowhere.yaml")], capsys, "nowhere.yaml")


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in status  # a zombie has exited


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc (Linux)")
def test_workers_stop_when_the_compare_is_killed(tmp_path):
    import signal
    import subprocess
    import time

    out = tmp_path / "report"
    args = [*BASE, "--steps", "1000000", "--seeds", "2", "--out", str(out)]
    code = "import sys; from fleet.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, *args])
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (out / "runs").is_dir():
            time.sleep(0.2)
        while time.monotonic() < deadline and len(workers) < 2:
            workers = [
                c
                for c in _children(proc.pid)
                if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text()
            ]
            time.sleep(0.2)
        assert len(workers) == 2, "the compare did not start its two workers"
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(map(_alive, workers)):
            time.sleep(0.2)
        assert not any(map(_alive, workers)), "a worker outlived the compare"
    finally:
        proc.kill()
        for pid in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_one_seed_names_no_winner():
    """Resampling one seed gives the point as its own interval: no interval, no winner."""
    from fleet.evaluate import METRICS, Metric
    from fleet.report import over_seeds, verdicts

    assert over_seeds([0.9]) == Metric(0.9)
    assert over_seeds([None]) == Metric(None)
    two = over_seeds([0.9, 0.7])
    assert two.low is not None and two.low <= 0.8 <= two.high
    one = {name: {k: over_seeds([v]) for k in METRICS} for name, v in (("a", 0.9), ("b", 0.5))}
    lines = verdicts(one, shared=False)
    assert lines and all("not decided" in v and "wins" not in v for v in lines), lines


@pytest.mark.slow
def test_a_run_an_older_fleet_evaluated_still_reports(report):
    """Its eval/metrics.json lacks the metrics added since (the point ratios): a rerun still
    writes the report, averaging those over the runs that have them."""
    path = report / "runs" / "shared__1" / "eval" / "metrics.json"
    saved = path.read_text()
    older = json.loads(saved)
    for key in ("point_length_ratio", "point_turns_ratio"):
        del older["metrics"][key]
    path.write_text(json.dumps(older))
    try:
        assert main([*BASE, "--seeds", "2", "--out", str(report)]) == 0
        over = json.loads((report / "results.json").read_text())["over_seeds"]["shared"]
        only = _metrics(report)["shared__0"]["point_length_ratio"]
        assert over["point_length_ratio"]["value"] == (
            None if only is None else pytest.approx(only)
        )
        assert over["point_length_ratio"]["low"] is None  # one seed: no interval
    finally:
        path.write_text(saved)
