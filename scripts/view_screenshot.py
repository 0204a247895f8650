"""Write the viewer's example page and its screenshot for the docs.

    python scripts/view_screenshot.py [--episodes 3]

Flies ``pretrained:fleet_inspection`` on its first evaluation plants (``fleet eval --export``),
writes ``docs/examples/fleet_inspection_view.html`` with ``fleet view``, opens it from disk in
headless Debian Chromium (Playwright, as the tests do: no request may leave the file) and saves
``docs/images/viewer.png`` at a step in mid-flight. Needs ``/usr/bin/chromium``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from playwright.sync_api import sync_playwright

from fleet.cli import main
from fleet.view import CHROMIUM_ARGS

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "examples" / "fleet_inspection_view.html"
SHOT = ROOT / "docs" / "images" / "viewer.png"


def write_page(episodes: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        traj = Path(tmp) / "traj.json"
        argv = ["eval", "pretrained:fleet_inspection", "--episodes", str(episodes)]
        argv += ["--no-oracle", "--out", f"{tmp}/eval", "--export", str(traj), "--quiet"]
        if main(argv) or main(["view", str(traj), "--out", str(PAGE)]):
            sys.exit("fleet eval / fleet view failed")


def screenshot(step_fraction: float, uav: int) -> None:
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    outside: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=list(CHROMIUM_ARGS))
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.route(
            "**/*",
            lambda r: (
                r.continue_()
                if r.request.url.startswith("file:")
                else (outside.append(r.request.url), r.abort())
            ),
        )
        page.goto(PAGE.as_uri())
        page.wait_for_function("() => document.body.dataset.ready === '1'", timeout=60_000)
        steps = page.evaluate("fleetView.summary().steps")
        page.evaluate(f"fleetView.pick({uav}); fleetView.setStep({round(steps * step_fraction)})")
        page.wait_for_timeout(300)
        SHOT.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(SHOT))
        browser.close()
    if outside:
        sys.exit(f"the page asked the network for {outside}")


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3, help="episodes in the example page")
    p.add_argument("--at", type=float, default=0.55, help="step of the shot, as a fraction")
    p.add_argument("--uav", type=int, default=1, help="the UAV picked in the shot")
    return p.parse_args()


if __name__ == "__main__":
    args = parse()
    write_page(args.episodes)
    screenshot(args.at, args.uav)
    print(f"wrote {PAGE.relative_to(ROOT)} and {SHOT.relative_to(ROOT)}")
