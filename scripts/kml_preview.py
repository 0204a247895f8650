"""A picture of a ``fleet plan`` KML file (no KML viewer needed): routes, points, structures.

Reads the KML back (routes as LineStrings, inspection points as Points, structures as
Polygons or LineStrings) and draws it from above in longitude / latitude, with each route's
height above the plant's ground in a second panel along the route.

    python scripts/kml_preview.py runs/plan/fleet.kml docs/images/fleet_plan_kml.png
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

NS = {"k": "http://www.opengis.net/kml/2.2"}


def _coords(node: ET.Element) -> np.ndarray:
    text = node.find(".//k:coordinates", NS).text
    return np.array([[float(v) for v in c.split(",")] for c in text.split()])


def _folders(path: Path) -> dict[str, list[tuple[str, ET.Element]]]:
    root = ET.parse(path).getroot()
    out = {}
    for folder in root.iter(f"{{{NS['k']}}}Folder"):
        marks = folder.findall("k:Placemark", NS)
        out[folder.find("k:name", NS).text] = [(m.find("k:name", NS).text, m) for m in marks]
    return out


def draw(kml: Path, png: Path) -> None:
    folders = _folders(kml)
    fig, (top, side) = plt.subplots(
        1, 2, figsize=(12, 6), gridspec_kw={"width_ratios": [1.3, 1]}, dpi=110
    )
    lat0 = None
    for _name, mark in folders.get("structures", []):
        c = _coords(mark)
        if mark.find(".//k:Polygon", NS) is not None:
            top.fill(c[:, 0], c[:, 1], color="#999999", alpha=0.8, lw=0.5, ec="#444444")
        else:
            top.plot(c[:, 0], c[:, 1], color="#444444", lw=1.0, ls="--")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (name, mark) in enumerate(folders.get("routes", [])):
        c = _coords(mark)
        lat0 = c[0, 1] if lat0 is None else lat0
        color = colors[k % len(colors)]
        top.plot(c[:, 0], c[:, 1], color=color, lw=1.3, label=name)
        top.plot(c[0, 0], c[0, 1], "o", color=color, ms=5)
        step = np.linalg.norm(
            np.diff(c[:, :2], axis=0) * [111_320 * math.cos(math.radians(c[0, 1])), 110_540], axis=1
        )
        along = np.concatenate([[0.0], np.cumsum(np.hypot(step, np.diff(c[:, 2])))])
        side.plot(along, c[:, 2], color=color, lw=1.2, label=name)
    points = [_coords(m)[0] for _n, m in folders.get("inspection points", [])]
    if points:
        p = np.array(points)
        top.scatter(
            p[:, 0],
            p[:, 1],
            marker="*",
            s=90,
            color="gold",
            ec="k",
            lw=0.5,
            zorder=5,
            label="inspection points",
        )
    if lat0 is not None:
        top.set_aspect(1.0 / math.cos(math.radians(lat0)))
    top.set_xlabel("longitude (°)")
    top.set_ylabel("latitude (°)")
    top.ticklabel_format(useOffset=False)
    top.tick_params(axis="x", labelrotation=30)
    top.legend(fontsize=7, loc="best")
    top.set_title(f"{kml.name}: routes from above")
    side.set_xlabel("metres along the route (take-off first)")
    side.set_ylabel("height above the plant's ground (m)")
    side.set_title("height along each route")
    side.grid(alpha=0.3)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("kml", type=Path)
    parser.add_argument("png", type=Path)
    args = parser.parse_args(argv)
    draw(args.kml, args.png)
    print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
