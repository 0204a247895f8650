"""The viewer's page: a trajectory export made compact, inlined with three.js into one HTML file.

The page needs nothing but itself: the three.js bundle (``assets/three.min.js``, the global
``THREE`` with ``OrbitControls``) and the viewer (``assets/viewer.js``) are its one inline
script, and the data sits beside it as a JSON block (never run). Its Content-Security-Policy
forbids every fetch, and names that script and the page's style by their sha256: no other
script runs, an inline event handler included, even if a string of the export reached the
page as markup (the viewer writes every string as text). The export is validated first
(:func:`fleet.trajectory.validate_export`).

The data (:func:`view_data`) keeps positions and battery to 6 decimals (errors below 5e-7
cells), drops integral floats' ``.0``, stores each run of coordinates as one flat list and
stores an episode's plant once for all the episodes that share it.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import re
from collections.abc import Iterable
from importlib import resources
from typing import Any

from fleet.trajectory import Episode, Obstacle, TrajectoryExport, Uav, validate_export

DIGITS = 6  # decimals kept of positions and battery fractions
MESH_DIGITS = 4  # decimals kept of mesh vertices
#: the page's one style element
STYLE_RE = re.compile(r"<style>(.*?)</style>", re.S)


class ViewError(ValueError):
    """A trajectory export the viewer cannot show (the message is one line)."""


def asset(name: str) -> str:
    """The text of the packaged file ``fleet/view/assets/<name>``."""
    return (resources.files("fleet.view") / "assets" / name).read_text(encoding="utf-8")


def _num(x: float, digits: int = DIGITS) -> float | int:
    r = round(float(x), digits)
    return int(r) if r.is_integer() else r


def _flat(rows: Iterable[Iterable[float]], digits: int = DIGITS) -> list[float | int]:
    """Rows of numbers (T, 3) as one flat list, rounded."""
    return [_num(v, digits) for row in rows for v in row]


def _obstacle(o: Obstacle) -> dict[str, Any]:
    out: dict[str, Any] = {
        "shape": o.shape,
        "kind": o.kind or o.shape,
        "center": list(o.center),
        "sizes": list(o.sizes),
        "yaw": o.yaw,
    }
    if o.axis is not None:
        out["axis"] = list(o.axis)
    if o.vertices is not None and o.faces is not None:
        out["vertices"] = _flat(o.vertices, MESH_DIGITS)
        out["faces"] = [v for f in o.faces for v in f]
    return out


def _uav(u: Uav) -> dict[str, Any]:
    return {
        "agent": u.agent,
        "outcome": u.outcome,
        "crash": u.crash,
        "positions": _flat(u.positions),
        "actions": list(u.actions),
        "assigned": list(u.assigned),
        "battery": [_num(b) for b in u.battery] if u.battery is not None else None,
    }


def _episode(e: Episode, scene_index: int) -> dict[str, Any]:
    scene = e.scene
    return {
        "episode": e.episode,
        "seed": e.seed,
        "steps": max(len(u.positions) - 1 for u in e.uavs),
        "scene": scene_index,
        "targets": [[_num(v) for v in t.position] for t in scene.targets],
        "targets_inspected": e.targets_inspected,
        "targets_inspected_end": [t.inspected for t in scene.targets],
        "target_radius": scene.target_radius,
        "target_mode": scene.target_mode,
        "uav_radius": scene.uavs.radius if scene.uavs else 0.4,
        "wind": [_num(v, 3) for v in scene.wind_kmh or (0, 0, 0)],
        "inspected_at": [list(x) if x else None for x in e.inspected_at]
        if e.inspected_at is not None
        else None,
        "uavs": [_uav(u) for u in e.uavs],
    }


def view_data(
    export: TrajectoryExport | dict[str, Any],
    episodes: int | None = None,
    title: str | None = None,
) -> dict[str, Any]:
    """What the page draws: the first ``episodes`` (default all) episodes of ``export`` (the
    trajectory export, :func:`fleet.runs.trajectories`, validated here if it is a dict),
    compact; ``title`` heads the page."""
    if not isinstance(export, TrajectoryExport):
        export = validate_export(export, "export")
    eps = export.episodes
    if not eps:
        raise ViewError("no episodes with flights in it (export with fleet eval --export)")
    if episodes is not None:
        eps = eps[:episodes]
    scenes: list[dict[str, Any]] = []
    index: dict[str, int] = {}
    out = []
    for e in eps:
        plant = {
            "bounds": [_num(b) for b in e.scene.bounds],
            "obstacles": [_obstacle(o) for o in e.scene.obstacles],
        }
        key = json.dumps(plant, sort_keys=True)
        if key not in index:
            index[key] = len(scenes)
            scenes.append(plant)
        out.append(_episode(e, index[key]))
    meta = {
        k: getattr(export, k)
        for k in ("run", "scenario", "learner", "policy", "eval_seed")
        if getattr(export, k) is not None
    }
    meta["title"] = title or f"fleet view — {export.scenario or 'flights'}"
    return {
        "meta": meta,
        "action_offsets": [list(o) for o in export.action_offsets]
        if export.action_offsets
        else None,
        "scenes": scenes,
        "episodes": out,
    }


def _script_json(data: Any) -> str:
    """JSON that is safe inside a <script> element ("<" only occurs inside strings)."""
    return json.dumps(data, separators=(",", ":")).replace("<", "\\u003c")


def csp_hash(text: str) -> str:
    """The Content-Security-Policy source of an inline element whose text is ``text``."""
    digest = hashlib.sha256(text.encode("utf-8")).digest()
    return f"'sha256-{base64.b64encode(digest).decode()}'"


def view_html(data: dict[str, Any]) -> str:
    """The self-contained page of ``data`` (:func:`view_data`)."""
    script = asset("three.min.js") + "\n" + asset("viewer.js")
    if "</script" in script.lower():
        raise ViewError("the viewer's script holds </script>: it cannot be inlined")
    template = asset("page.html")
    style = STYLE_RE.search(template)[1]
    parts = {
        "TITLE": html.escape(data["meta"]["title"]),
        "DATA": _script_json(data),
        "SCRIPT": script,
        "SCRIPT_HASH": csp_hash(script),
        "STYLE_HASH": csp_hash(style),
    }
    # one pass, so that nothing inserted is read again as a marker
    return re.sub(r"@@([A-Z_]+)@@", lambda m: parts[m[1]], template)
