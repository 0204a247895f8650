"""Fuzzing what comes in from outside: trajectory exports damaged from a real one, the options of
``fleet view`` and ``fleet plan``, and the pretrained models' manifest and files (a temp copy).

Every case ends in exit 0 (``fleet plan``: or 1, some UAV without a plan) or one clean line on
stderr with exit 2, never a traceback, within a bounded time. The examples are few and the
deadline generous (a shared 2-core machine), so the module takes seconds.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from view_helpers import hover_export

from fleet.cli import main
from fleet.errors import RunError
from fleet.pretrained import package_root, pretrained_run

FUZZ = settings(
    max_examples=40,
    deadline=10_000,  # ms per example
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,  # the same cases on every run: a failure repeats
)
#: seconds one case may take, however large what it was given
CASE_SECONDS = 20.0


def _clean(argv: list[str], capsys, ok: tuple[int, ...] = (0,)) -> tuple[int, str]:
    """``fleet ARGV``: exit code in ``ok``, or 2 with one line on stderr and no traceback."""
    start = time.monotonic()
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out = capsys.readouterr()
    assert time.monotonic() - start < CASE_SECONDS, f"{argv} took too long"
    assert "Traceback" not in out.err + out.out
    if code not in ok:
        assert code == 2, f"exit {code}: {out.err!r}"
        assert len(out.err.splitlines()) == 1, out.err
    return int(code or 0), out.err


# ---------------------------------------------------------------------- exports
@pytest.fixture(scope="module")
def export() -> dict:
    return hover_export("fleet_inspection", 6)


def _paths(data: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path in ``data`` (dict keys and list indices), lists cut to 3 items."""
    out = [prefix]
    if isinstance(data, dict):
        for k, v in data.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data[:3]):
            out += _paths(v, (*prefix, i))
    return out


NASTY = st.one_of(
    st.sampled_from([None, True, False, 0, -1, 2**63, 1e308, -1e308, math.nan, math.inf]),
    st.sampled_from(["", "x", "<img src=x onerror=alert(1)>", "\n", "uav_0", "box", "99"]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.text(max_size=20),
    st.just([]),
    st.just({}),
    st.lists(st.floats(), max_size=5),
    st.just([[0.5, 0.5, 0.5]] * 100_000),  # a huge array
    st.just("x" * 1_000_000),  # a huge string
)


@st.composite
def damaged(draw, export: dict) -> dict:
    """``export`` with one to three changes at key paths drawn from it: a value replaced by
    a nasty one, a key removed, or a list grown huge."""
    data = copy.deepcopy(export)
    paths = _paths(export)[1:]
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths))
        parent = data
        try:
            for part in path[:-1]:
                parent = parent[part]
            action = draw(st.sampled_from(["replace", "remove", "grow"]))
            if action == "remove" and isinstance(parent, dict):
                parent.pop(path[-1], None)
            elif action == "grow" and isinstance(parent[path[-1]], list) and parent[path[-1]]:
                items = parent[path[-1]]  # 20,000 times, or as often as ~20 MB of JSON allows
                times = min(20_000, 20_000_000 // len(json.dumps(items)))
                parent[path[-1]] = items * max(2, times)
            else:
                parent[path[-1]] = draw(NASTY)
        except (KeyError, IndexError, TypeError):
            continue  # an earlier change removed or replaced what this path led to
    return data


def test_damaged_exports_are_one_line_or_a_page(export, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("fuzz_export")
    seen = {0: 0, 2: 0}

    @FUZZ
    @given(data=st.data())
    def case(data) -> None:
        bad = data.draw(damaged(export))
        path = tmp / "traj.json"
        path.write_text(json.dumps(bad))
        code, err = _clean(["view", str(path), "--out", str(tmp / "t.html"), "--quiet"], capsys)
        seen[code] += 1
        if code == 2:
            assert str(path) in err

    case()
    assert seen[2] > seen[0] > 0 or seen[2] > 10  # most damage is found; some is harmless


@FUZZ
@given(raw=st.binary(max_size=2_000) | st.text(max_size=2_000).map(str.encode))
def test_any_bytes_are_one_line(raw, tmp_path_factory, capsys):
    path = tmp_path_factory.mktemp("fuzz_bytes") / "traj.json"
    path.write_bytes(raw)
    assert _clean(["view", str(path), "--quiet"], capsys)[0] == 2


def test_deep_nesting_is_one_line(tmp_path, capsys):
    path = tmp_path / "traj.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    _, err = _clean(["view", str(path), "--quiet"], capsys)
    assert "not JSON" in err or "not a trajectory export" in err


# ---------------------------------------------------------------------- options
ODD = st.one_of(
    st.sampled_from(["", "0", "-1", "1", "3", "nan", "inf", "1e308", "99999999999999999999"]),
    st.sampled_from(["-", "--", "pretrained:", "pretrained:../../etc", "/", "/dev/null"]),
    st.text(max_size=12).filter(lambda s: "\x00" not in s),
    st.integers(-(2**70), 2**70).map(str),
    st.floats().map(str),
)


def test_view_options(export, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("fuzz_view")
    traj = tmp / "traj.json"
    traj.write_text(json.dumps(export))

    @FUZZ
    @given(
        episodes=st.none() | ODD,
        seed=st.none() | ODD,
        out=st.none() | ODD.map(lambda s: str(tmp / "o" / s) if s else s),
    )
    def case(episodes, seed, out) -> None:
        argv = ["view", str(traj), "--quiet"]
        for option, value in (("--episodes", episodes), ("--seed", seed), ("--out", out)):
            if value is not None:
                argv += [option, value]
        _clean(argv, capsys)

    case()


@pytest.mark.slow
def test_plan_options(tmp_path_factory, capsys):
    """``fleet plan pretrained:fleet_inspection`` with odd options: each case has at least one
    odd value (a plan that flies takes seconds; a few of the odd values are legal)."""
    tmp = tmp_path_factory.mktemp("fuzz_plan")
    valid = {"--seed": "0", "--format": "kml", "--margin": "0.1", "--tolerance": "0.5"}
    odd = {
        "--seed": ODD,
        "--format": ODD | st.sampled_from(["plan,plan", "kml,", ",", "PLAN", "wpl,kml,x"]),
        "--margin": ODD | st.sampled_from(["-0.1", "1e9", "1e-300"]),
        "--tolerance": ODD,
        "--scenario": ODD | st.sampled_from(["single_uav", "power_station", "nowhere.yaml"]),
    }

    @settings(FUZZ, max_examples=15, deadline=None)
    @given(option=st.sampled_from(sorted(odd)), data=st.data())
    def case(option, data) -> None:
        value = data.draw(odd[option])
        others = data.draw(st.lists(st.sampled_from(sorted(valid)), unique=True, max_size=2))
        argv = ["plan", "pretrained:fleet_inspection", "--out", str(tmp / "p"), "--quiet"]
        for name in others:
            if name != option:
                argv += [name, valid[name]]
        _clean([*argv, option, value], capsys, ok=(0, 1))

    case()


# ---------------------------------------------------------------------- the pretrained manifest
@pytest.fixture(scope="module")
def shipped(tmp_path_factory) -> Path:
    """A copy of the shipped pretrained models (never the package's own files)."""
    root = tmp_path_factory.mktemp("pretrained") / "pretrained"
    shutil.copytree(package_root(), root, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    return root


@st.composite
def tampered(draw, root: Path) -> tuple[dict, dict[str, bytes | None]]:
    """A changed manifest (a checksum, a scenario digest, a key, a type) and changed files (a
    byte flipped, truncated, missing): (manifest, relative path -> new bytes or None)."""
    manifest = json.loads((root / "manifest.json").read_text())
    entry = manifest["models"]["single_uav"]
    files: dict[str, bytes | None] = {}
    for _ in range(draw(st.integers(1, 2))):
        what = draw(st.sampled_from(["checksum", "scenario", "key", "type", "file", "missing"]))
        name = draw(st.sampled_from(sorted(entry["files"])))
        if what == "checksum":
            digest = entry["files"][name]
            k = draw(st.integers(0, len(digest) - 1))
            entry["files"][name] = digest[:k] + ("0" if digest[k] != "0" else "1") + digest[k + 1 :]
        elif what == "scenario":
            entry["scenario_sha256"] = draw(st.text(max_size=64))
        elif what == "key":
            entry.pop(draw(st.sampled_from(sorted(entry))))
        elif what == "type":
            entry[draw(st.sampled_from(sorted(entry)))] = draw(NASTY.filter(lambda v: v != {}))
        else:
            data = (root / "single_uav" / name).read_bytes()
            cut = draw(st.integers(0, max(len(data) - 1, 0)))
            files[name] = None if what == "missing" else data[:cut] + bytes([data[cut] ^ 1])
    return manifest, files


def test_a_tampered_manifest_or_model_is_one_line(shipped, tmp_path_factory):
    @settings(FUZZ, max_examples=25)
    @given(data=st.data())
    def case(data) -> None:
        manifest, files = data.draw(tampered(shipped))
        root = tmp_path_factory.mktemp("tampered")
        shutil.copytree(shipped, root, dirs_exist_ok=True)
        (root / "manifest.json").write_text(json.dumps(manifest))
        for name, content in files.items():
            path = root / "single_uav" / name
            path.unlink() if content is None else path.write_bytes(content)
        try:
            pretrained_run("single_uav", root)
        except RunError as exc:
            assert len(str(exc).splitlines()) == 1 and "pretrained:single_uav" in str(exc)
        else:  # only a change that touches nothing checked can pass
            assert not files

    case()
