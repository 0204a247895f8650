"""The viewer's page: a trajectory export made compact, inlined with three.js into one HTML file.

The page needs nothing but itself: the three.js bundle (``assets/three.min.js``, the global
``THREE`` with ``OrbitControls``), the viewer (``assets/viewer.js``) and the data are inlined,
and its Content-Security-Policy forbids every fetch. The data (:func:`view_data`) keeps
positions and battery to 6 decimals (errors below 5e-7 cells), drops integral floats' ``.0``,
stores each run of coordinates as one flat list and stores an episode's plant once for all the
episodes that share it.
"""

from __future__ import annotations

import html
import json
import re
from importlib import resources
from typing import Any

DIGITS = 6  # decimals kept of positions and battery fractions
MESH_DIGITS = 4  # decimals kept of mesh vertices

_OBSTACLE_KEYS = ("shape", "kind", "center", "sizes", "yaw", "axis")


class ViewError(ValueError):
    """A trajectory export the viewer cannot show (the message is one line)."""


def asset(name: str) -> str:
    """The text of the packaged file ``fleet/view/assets/<name>``."""
    return (resources.files("fleet.view") / "assets" / name).read_text(encoding="utf-8")


def _num(x: float, digits: int = DIGITS) -> float | int:
    r = round(float(x), digits)
    return int(r) if r.is_integer() else r


def _flat(rows: Any, digits: int = DIGITS) -> list[float | int]:
    """Rows of numbers (T, 3) as one flat list, rounded."""
    return [_num(v, digits) for row in rows for v in row]


def _obstacle(d: dict[str, Any]) -> dict[str, Any]:
    out = {k: d[k] for k in _OBSTACLE_KEYS if k in d}
    out["kind"] = d.get("kind") or d.get("shape", "")
    if "vertices" in d and "faces" in d:
        out["vertices"] = _flat(d["vertices"], MESH_DIGITS)
        out["faces"] = [int(v) for f in d["faces"] for v in f]
    return out


def _uav(u: dict[str, Any]) -> dict[str, Any]:
    battery = u.get("battery")
    return {
        "agent": u["agent"],
        "outcome": u.get("outcome"),
        "crash": u.get("crash"),
        "positions": _flat(u["positions"]),
        "actions": [int(a) for a in u.get("actions") or []],
        "assigned": [int(g) for g in u.get("assigned") or []],
        "battery": [_num(b) for b in battery] if battery is not None else None,
    }


def _episode(e: dict[str, Any], scene_index: int) -> dict[str, Any]:
    scene = e["scene"]
    uavs = [_uav(u) for u in e["uavs"]]
    targets = scene.get("targets", [])
    return {
        "episode": e.get("episode"),
        "seed": e.get("seed"),
        "steps": max(len(u["positions"]) // 3 - 1 for u in uavs),
        "scene": scene_index,
        "targets": [[_num(v) for v in t["position"]] for t in targets],
        "targets_inspected": e.get("targets_inspected"),
        "targets_inspected_end": [bool(t.get("inspected")) for t in targets],
        "target_radius": scene.get("target_radius", 1.0),
        "target_mode": scene.get("target_mode"),
        "uav_radius": (scene.get("uavs") or {}).get("radius", 0.4),
        "wind": [_num(v, 3) for v in scene.get("wind_kmh") or (0, 0, 0)],
        "inspected_at": e.get("inspected_at"),
        "uavs": uavs,
    }


def view_data(
    export: dict[str, Any], episodes: int | None = None, title: str | None = None
) -> dict[str, Any]:
    """What the page draws: the first ``episodes`` (default all) episodes of ``export`` (the
    trajectory export, :func:`fleet.runs.trajectories`), compact; ``title`` heads the page."""
    eps = export.get("episodes")
    if not isinstance(eps, list) or not eps:
        raise ViewError("no episodes with flights in it (export with fleet eval --export)")
    if episodes is not None:
        eps = eps[:episodes]
    scenes: list[dict[str, Any]] = []
    index: dict[str, int] = {}
    out = []
    for e in eps:
        scene = e.get("scene") or {}
        plant = {
            "bounds": [_num(b) for b in scene.get("bounds", (1, 1, 1))],
            "obstacles": [_obstacle(o) for o in scene.get("obstacles", [])],
        }
        key = json.dumps(plant, sort_keys=True)
        if key not in index:
            index[key] = len(scenes)
            scenes.append(plant)
        out.append(_episode(e, index[key]))
    meta = {
        k: export[k] for k in ("run", "scenario", "learner", "policy", "eval_seed") if k in export
    }
    meta["title"] = title or f"fleet view — {export.get('scenario', 'flights')}"
    return {
        "meta": meta,
        "action_offsets": export.get("action_offsets"),
        "scenes": scenes,
        "episodes": out,
    }


def _script_json(data: Any) -> str:
    """JSON that is safe inside a <script> element ("<" only occurs inside strings)."""
    return json.dumps(data, separators=(",", ":")).replace("<", "\\u003c")


def view_html(data: dict[str, Any]) -> str:
    """The self-contained page of ``data`` (:func:`view_data`)."""
    parts = {
        "TITLE": html.escape(data["meta"]["title"]),
        "DATA": _script_json(data),
        "THREE": asset("three.min.js"),
        "VIEWER": asset("viewer.js"),
    }
    # one pass, so that nothing inserted is read again as a marker
    return re.sub(r"@@(TITLE|DATA|THREE|VIEWER)@@", lambda m: parts[m[1]], asset("page.html"))
