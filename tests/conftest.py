"""Shared fixtures: headless matplotlib, the shipped scenarios, and hand-built plants.

Hand-built plants (:func:`make_scenario`) are small (40 x 40 x 20 cells), have fixed starts and
targets, no random obstacles, no wind and no gusts, so every step of a behaviour test can be
worked out by hand. Pass nested overrides as keyword arguments (dicts merge, lists replace):

    make_scenario(uavs={"positions": [[5.5, 5.5, 5.5]]}, wind={"speed_kmh": 30.0})
"""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

os.environ["MPLBACKEND"] = "Agg"  # headless, set before anything imports matplotlib

import numpy as np
import pytest

from fleet.envs import InspectionEnv
from fleet.envs.scenario import Scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = ROOT / "scenarios"
SCENARIO_FILES = sorted(SCENARIO_DIR.glob("*.yaml"))
SCENARIO_IDS = [p.stem for p in SCENARIO_FILES]

assert SCENARIO_FILES, f"no scenario files in {SCENARIO_DIR}"

#: rewards that make a step's reward exactly its end bonus (no shaping terms)
NO_SHAPING = {"climb_weight": 0.0, "target_weight": 0.0, "idle": 0.0}


def merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in: nested dicts merge, everything else is replaced."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def base_dict() -> dict[str, Any]:
    """A calm, empty 40 x 40 x 20 plant: one UAV at a fixed start, one fixed common target."""
    return {
        "name": "hand_built",
        "world": {"bounds": [40.0, 40.0, 20.0]},
        "obstacles": {"fixed": [], "random": []},
        "uavs": {
            "count": 1,
            "radius": 0.4,
            "step": 1.0,
            "start": {"low": [1.0, 1.0, 1.0], "high": [39.0, 39.0, 19.0]},
            "positions": [[5.5, 5.5, 5.5]],
            "separation": 0.0,
            "mutual_collisions": True,
        },
        "targets": {
            "mode": "common",
            "count": 1,
            "region": {"low": [1.0, 1.0, 1.0], "high": [39.0, 39.0, 19.0]},
            "points": [[35.5, 35.5, 5.5]],
            "radius": 1.5,
            "clearance": 0.0,
            "min_start_distance": 0.0,
        },
        "wind": {
            "speed_kmh": 0.0,
            "speed_jitter_kmh": 0.0,
            "direction_deg": 0.0,
            "vertical_kmh": 0.0,
            "gusts": {"sigma_kmh": 0.0, "tau_steps": 20.0},
            "drift_gain": 0.01,
        },
        "battery": {"capacity": 1000.0},
        "episode": {"max_steps": 200},
    }


def make_scenario(**overrides: Any) -> Scenario:
    """A validated hand-built scenario: :func:`base_dict` with ``overrides`` merged in."""
    return scenario_from_dict(merged(base_dict(), overrides), source="<hand_built>")


def make_env(seed: int = 0, **overrides: Any) -> tuple[InspectionEnv, dict, dict]:
    """An :class:`InspectionEnv` on a hand-built scenario, reset with ``seed``."""
    env = InspectionEnv(make_scenario(**overrides))
    obs, infos = env.reset(seed=seed)
    return env, obs, infos


def box_spec(center, size, yaw: float = 0.0) -> dict[str, Any]:
    return {"shape": "box", "center": list(center), "size": list(size), "yaw": yaw}


def random_actions(env: InspectionEnv, rng: np.random.Generator) -> dict[str, int]:
    """One uniformly random action for every agent still flying."""
    return {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}


@pytest.fixture(params=SCENARIO_FILES, ids=SCENARIO_IDS)
def scenario_path(request) -> Path:
    """Each shipped scenario file in turn."""
    return request.param


def fails_with_one_line(argv: list[str], capsys, *needles: str) -> str:
    """``fleet argv`` exits 2 with one line on stderr (no traceback) holding every needle."""
    from fleet.cli import main

    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors exit from inside parse_args
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, f"exit code {code}, stderr: {err!r}"
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {lines!r}"
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"
    return lines[0]


@pytest.fixture
def one_torch_thread():
    """Tiny nets: one intra-op thread is as fast, and does not slow down tenfold when other
    processes hold the cores (OpenMP threads waiting on each other). Use it with
    ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
