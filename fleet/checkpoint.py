"""Checkpoints and resume: ``checkpoint.pt`` holds everything a run's future depends on, so a
resume from it is the run that was not stopped (resume format 2).

:func:`write` adds the file format, the resume format, the run id and the process's global
RNGs (torch, CUDA, numpy, Python) to the run's own parts; :func:`read` loads a checkpoint and
checks that this fleet can resume it and that it belongs to the folder's run (the run id in
config.json) before anything is changed; :func:`restore_global_rngs` puts the RNGs back.
"""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fleet.errors import RunError
from fleet.run_io import CHECKPOINT_FORMAT, atomic_torch_save, load_saved

#: what a checkpoint holds: 2 = everything the run's future depends on, with the run's id
#: (format 1, fleet before exact resume, is no longer read)
RESUME_FORMAT = 2


def write(out: Path, run_id: str, parts: dict[str, Any]) -> None:
    """``out/checkpoint.pt``: ``parts`` (the learner's, the env copies', the logs' state...)
    with the formats, the run id and the global RNGs; atomic (temp file and rename)."""
    state = {"format": CHECKPOINT_FORMAT, "resume": RESUME_FORMAT, "run_id": run_id}
    state.update(parts)
    state.update(_global_rngs())
    atomic_torch_save(state, out / "checkpoint.pt")


def read(out: Path) -> tuple[dict[str, Any], str | None]:
    """The checkpoint in run folder ``out`` and the folder's run id; :class:`RunError` (one
    line) when this fleet cannot resume it or it belongs to another run."""
    path = out / "checkpoint.pt"
    state = load_saved(path, "checkpoint", missing=f"{path}: no checkpoint in this run folder")
    version = state.get("resume", 1)
    if version == 1:
        raise RunError(
            f"{path}: written by an older fleet (resume format 1), which this one no longer "
            "resumes; train the run again in another folder"
        )
    if version != RESUME_FORMAT:
        raise RunError(
            f"{path}: written by a newer fleet (resume format {version}, this "
            f"one reads {RESUME_FORMAT})"
        )
    run_id = config_run_id(out)
    if state.get("run_id") != run_id:
        raise RunError(
            f"{path}: belongs to another run (run id {state.get('run_id')}, "
            f"this folder's config.json: {run_id}); resume the folder it "
            "came from, or move it away"
        )
    return state, run_id


def config_run_id(out: Path) -> str | None:
    """The run id in ``out``'s config.json (None for runs of fleet before ids)."""
    try:
        return json.loads((out / "config.json").read_text()).get("run_id")
    except (OSError, json.JSONDecodeError, AttributeError):
        raise RunError(f"{out / 'config.json'}: unreadable") from None


def _global_rngs() -> dict[str, Any]:
    """The global RNGs: anything drawn outside the learner's and the envs' own generators (a
    plugin, a library) is seeded and kept too."""
    return {
        "torch_rng": torch.get_rng_state(),
        "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else [],
        "numpy_rng": json.dumps(_numpy_global_state()),
        "python_rng": json.dumps(random.getstate()),
    }


def restore_global_rngs(state: dict[str, Any]) -> None:
    """Put the global RNGs of checkpoint ``state`` back (torch's last: nothing may draw after)."""
    _set_numpy_global_state(json.loads(state["numpy_rng"]))
    random.setstate(_tuples(json.loads(state["python_rng"])))
    if state["cuda_rng"]:
        torch.cuda.set_rng_state_all(state["cuda_rng"])
    torch.set_rng_state(state["torch_rng"])


def _numpy_global_state() -> dict[str, Any]:
    """numpy's global generator (``np.random.*``) as JSON-able data."""
    state = np.random.get_state(legacy=False)
    return {**state, "state": {**state["state"], "key": state["state"]["key"].tolist()}}


def _set_numpy_global_state(state: dict[str, Any]) -> None:
    key = np.asarray(state["state"]["key"], dtype=np.uint32)
    np.random.set_state({**state, "state": {**state["state"], "key": key}})


def _tuples(value: Any) -> Any:
    """JSON lists back into the nested tuples of ``random.getstate()``."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value
