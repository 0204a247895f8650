"""Run-folder I/O: atomic writes, fleet's saved files and a run's config.json.

What ``fleet train`` writes into a run folder goes through a temp file and a rename, so a kill
never leaves half a file; ``fleet eval``, ``fleet compare`` and ``fleet render`` read the folder
back through :func:`load_run_config` and :func:`load_saved`. Errors a user can act on are
:class:`RunError` (re-exported from :mod:`fleet.errors`) with a one-line message.

The run folder::

    config.json         run id, resolved scenario + settings + versions (resume reads this,
                        not YAML)
    metrics.jsonl       one line per finished episode
    checkpoint.pt       latest checkpoint (atomic: temp file + rename; torch.load weights_only):
                        the run's whole state, so --resume continues it bitwise; the run id
    model.pt            the greedy Q-network's weights, dims and settings (vdn / qmix: the
                        agent network; the mixer only learns, it does not act)
    summary.json        budget, time, greedy evaluation on unseen seeds
    learning_curve.png  score per episode, moving average, success rate
    paths.png           greedy flights through the plant
    tb/                 TensorBoard scalars (when tensorboard is installed)
"""

from __future__ import annotations

import json
import os
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fleet.envs.scenario import Scenario, ScenarioError, scenario_from_dict
from fleet.errors import RunError
from fleet.settings import TrainSettings, upgrade_run_settings

__all__ = [
    "CHECKPOINT_FORMAT",
    "RATE_DEFINITIONS",
    "RunError",
    "atomic_torch_save",
    "atomic_write_bytes",
    "default_run_dir",
    "load_run_config",
    "load_saved",
    "remove_stale_temp_files",
    "save_model",
    "write_config",
]

#: the ``format`` of checkpoint.pt and model.pt (files fleet wrote, loaded weights_only)
CHECKPOINT_FORMAT = 1
#: what each rate of summary.json is a rate of (written into it)
RATE_DEFINITIONS = {
    "<outcome>_rate (reached, crashed, battery, timeout)": "fraction of the UAV flights that "
    "ended so (a flight: one UAV in one episode; in shared mode 'reached' means the fleet "
    "inspected every point while the UAV flew)",
    "crash_<cause>_rate": "fraction of the UAV flights that crashed by that cause (they sum to "
    "crashed_rate)",
    "success_rate": "common mode: fraction of the flights that reached the target; shared "
    "mode: fraction of the points inspected, per episode",
    "targets_inspected": "points inspected per episode (of the scenario's count)",
    "inspected_rate": "fraction of the points inspected, per episode",
    "mean_return": "return per UAV; mean_return_sum: the fleet's sum (the paper's score)",
}
#: the files of a run folder written through a temp file (``.<name>.tmp<pid>``)
ATOMIC_FILES = ("checkpoint.pt", "model.pt", "config.json", "summary.json", "metrics.jsonl")


def default_run_dir(scenario: Scenario, settings: TrainSettings, root: Path = Path("runs")) -> Path:
    """``runs/<scenario>__<learner>__<seed>__<date-time>``."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return root / f"{scenario.name}__{settings.learner}__{settings.seed}__{stamp}"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temp file, fsynced, then renamed over it."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def atomic_torch_save(obj: Any, path: Path) -> None:
    """``torch.save(obj, path)`` through a temp file, fsynced, then renamed over it."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(obj, tmp)
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def remove_stale_temp_files(folder: Path) -> None:
    """Delete the temp files that killed atomic writes left behind (``.<name>.tmp<pid>``)."""
    for name in ATOMIC_FILES:
        for tmp in folder.glob(f".{name}.tmp*"):
            tmp.unlink(missing_ok=True)


def load_saved(path: Path, what: str, missing: str | None = None) -> dict[str, Any]:
    """A ``checkpoint.pt`` or ``model.pt`` fleet wrote (``what``: "checkpoint" / "model"),
    loaded weights_only onto the CPU; :class:`RunError` (one line, ``missing`` when there is no
    such file) when it cannot be read or is no fleet file of :data:`CHECKPOINT_FORMAT`."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise RunError(missing or f"{path}: no such file") from None
    except Exception as exc:  # a truncated or foreign file: say so in one line
        raise RunError(f"{path}: unreadable {what} ({type(exc).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise RunError(f"{path}: not a fleet {what} (format {CHECKPOINT_FORMAT})")
    return state


def save_model(out: Path, qnet: dict[str, Any], dims: dict[str, int], dqn: dict[str, Any]) -> None:
    """``out/model.pt``: the greedy Q-network's weights ``qnet``, its ``dims`` (obs_dim,
    n_actions, n_agents) and the learner settings ``dqn`` it was trained with."""
    model = {"format": CHECKPOINT_FORMAT, "qnet": qnet, "dims": dims, "dqn": dqn}
    atomic_torch_save(model, out / "model.pt")


def write_config(out: Path, run_id: str, scenario: Scenario, settings: TrainSettings) -> None:
    """``config.json``: the run id, the resolved scenario and settings, and the versions (a
    resume reads this, not the YAML file)."""
    import fleet

    config = {
        "run_id": run_id,  # each checkpoint carries it: one of another run is refused
        "scenario": scenario.model_dump(mode="json", exclude={"source"}),
        "scenario_file": scenario.source,
        "settings": settings.model_dump(mode="json"),
        "dqn": settings.dqn_config().to_dict(),
        "learner": settings.learner,
        "versions": {
            "fleet": fleet.__version__,
            "torch": torch.__version__,
            "numpy": np.__version__,
            "python": sys.version.split()[0],
        },
    }
    atomic_write_bytes(out / "config.json", json.dumps(config, indent=2).encode())


def load_run_config(run_dir: Path) -> tuple[Scenario, dict[str, Any]]:
    """The scenario and settings a run was started with (from its config.json), the settings
    of runs written before ``training.greedy`` upgraded (:func:`upgrade_run_settings`), so
    such a run evaluates, renders and resumes with its rule."""
    path = Path(run_dir) / "config.json"
    try:
        config = json.loads(path.read_text())
    except (FileNotFoundError, NotADirectoryError):
        raise RunError(f"{run_dir}: not a run folder (no config.json)") from None
    except json.JSONDecodeError:
        raise RunError(f"{path}: unreadable (not JSON)") from None
    try:
        scenario = scenario_from_dict(config["scenario"], source=str(path))
    except (KeyError, ScenarioError) as exc:
        raise RunError(f"{path}: bad scenario ({exc})") from None
    return scenario, upgrade_run_settings(config["settings"])
