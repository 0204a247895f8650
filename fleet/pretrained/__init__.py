"""Pretrained models shipped as package data: ``pretrained:NAME`` in ``fleet eval`` and
``fleet render``.

Each model is a run folder (``NAME/config.json``, ``model.pt``, ``summary.json``, as
:class:`fleet.train.Trainer` leaves it) listed in ``manifest.json`` with its scenario, seed,
settings, training commit and machine, evaluation numbers and the sha256 of every file
(``scripts/make_pretrained.py`` writes both from a finished run). Before a model is handed
out, :func:`pretrained_run` checks its files against the manifest and its scenario against
the shipped scenario of the same name as it loads today.
"""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Any

from fleet.envs.scenario import Scenario, ScenarioError, load_scenario
from fleet.errors import RunError

PREFIX = "pretrained:"
MANIFEST_FORMAT = 1
FILES = ("config.json", "model.pt", "summary.json")
#: scenario keys that do not change the plant a model flies: the text, the recommended
#: training settings (how a model was trained is the manifest's ``settings``) and where the
#: plant lies on Earth (``geo:``, read by ``fleet plan`` only)
NOT_THE_PLANT = ("description", "training", "geo")


def package_root() -> Path:
    """The folder of the shipped models (inside the installed package)."""
    return Path(str(resources.files(__name__)))


def manifest(root: Path | None = None) -> dict[str, Any]:
    """The parsed ``manifest.json`` of ``root`` (default: the shipped models)."""
    path = (root or package_root()) / "manifest.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunError(f"{path}: no manifest of pretrained models") from None
    except json.JSONDecodeError:
        raise RunError(f"{path}: unreadable (not JSON)") from None
    if not isinstance(data, dict):
        raise RunError(f"{path}: not a manifest of pretrained models")
    if data.get("format") != MANIFEST_FORMAT:
        raise RunError(f"{path}: manifest format {data.get('format')!r}, not {MANIFEST_FORMAT}")
    return data


def names(root: Path | None = None) -> list[str]:
    """The names of the pretrained models, sorted."""
    return sorted(manifest(root)["models"])


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def plant_dump(scenario_json: dict[str, Any]) -> dict[str, Any]:
    """A scenario's JSON dump (as a run's ``config.json`` holds it) less :data:`NOT_THE_PLANT`."""
    return {k: v for k, v in scenario_json.items() if k not in NOT_THE_PLANT}


def scenario_sha256(scenario_json: dict[str, Any]) -> str:
    """The sha256 of a scenario's plant (:func:`plant_dump`) as canonical JSON."""
    text = json.dumps(plant_dump(scenario_json), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def changed_keys(old: Any, new: Any, prefix: str = "") -> list[str]:
    """The dotted keys where two JSON values differ (``obstacles[2].size``), in order."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in [*old, *(k for k in new if k not in old)]:
            path = f"{prefix}.{key}" if prefix else str(key)
            if key not in old or key not in new:
                out.append(path)
            else:
                out += changed_keys(old[key], new[key], path)
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [
            k
            for i, (a, b) in enumerate(zip(old, new, strict=True))
            for k in changed_keys(a, b, f"{prefix}[{i}]")
        ]
    return [] if old == new else [prefix or "(the whole scenario)"]


def as_read_today(scenario_json: dict[str, Any]) -> dict[str, Any]:
    """A saved scenario dump read by today's schema and dumped again: a key the schema has
    gained since takes its default, so a model trained before an optional key existed still
    matches a scenario file that does not set it. Unchanged where today's schema refuses the
    dump (then it is a change)."""
    try:
        return Scenario.model_validate(scenario_json).model_dump(mode="json", exclude={"source"})
    except (ValueError, ScenarioError):  # pydantic's ValidationError is a ValueError
        return scenario_json


def _checked_entry(entry: Any, label: str) -> dict[str, Any]:
    """A model's manifest entry, with the keys :func:`pretrained_run` reads, of their types;
    else a one-line :class:`RunError`."""
    files = entry.get("files") if isinstance(entry, dict) else None
    ok = isinstance(files, dict) and all(
        isinstance(k, str) and isinstance(v, str) and "/" not in k and k not in ("", ".", "..")
        for k, v in files.items()
    )
    for key in ("scenario", "scenario_sha256"):
        ok = ok and isinstance(entry.get(key), str)
    if not ok:
        raise RunError(f"{label}: its manifest entry is damaged (reinstall fleet)")
    return entry


def pretrained_run(name: str, root: Path | None = None) -> Path:
    """The run folder of the pretrained model ``name``, checked: its files match the
    manifest's sha256s and the shipped scenario it was trained on has not changed since;
    else a one-line :class:`RunError`."""
    root = root or package_root()
    models = manifest(root).get("models")
    label = f"{PREFIX}{name}"
    if not isinstance(models, dict) or name not in models:
        known = ", ".join(sorted(models)) if isinstance(models, dict) else "none"
        raise RunError(f"{label}: no such pretrained model (known: {known})")
    entry = _checked_entry(models[name], label)
    folder = root / name
    for file, want in entry["files"].items():
        path = folder / file
        if not path.is_file():
            raise RunError(f"{label}: {file} is missing from {folder} (reinstall fleet)")
        if sha256_file(path) != want:
            raise RunError(
                f"{label}: {file} does not match the manifest's sha256 (the file was changed "
                "after the model was packed; reinstall fleet)"
            )
    scenario_name = entry["scenario"]
    try:
        today = load_scenario(scenario_name).model_dump(mode="json", exclude={"source"})
    except ScenarioError as exc:
        raise RunError(f"{label}: its scenario no longer loads ({exc})") from None
    if scenario_sha256(today) != entry["scenario_sha256"]:
        trained = json.loads((folder / "config.json").read_text())["scenario"]
        trained = as_read_today(trained)
        if plant_dump(trained) == plant_dump(today):
            return folder  # only keys added to the schema since, at their defaults
        keys = changed_keys(plant_dump(trained), plant_dump(today))
        more = f" and {len(keys) - 2} more" if len(keys) > 2 else ""
        what = ", ".join(keys[:2]) + more if keys else "its sha256"
        raise RunError(
            f"{label}: the scenario {scenario_name} has changed since this model was trained "
            f"({what}); train a model of it with fleet train {scenario_name}"
        )
    return folder


def resolve_run_arg(arg: str | Path) -> tuple[Path, str | None]:
    """A command's RUN argument: ``pretrained:NAME`` -> ``(pretrained_run(NAME), NAME)``;
    anything else -> ``(Path(arg), None)``."""
    text = str(arg)
    if text.startswith(PREFIX):
        name = text[len(PREFIX) :]
        return pretrained_run(name), name
    return Path(arg), None
