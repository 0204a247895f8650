"""``fleet view``'s page in a real browser: headless Debian Chromium driven by Playwright.

The pages are written by ``fleet view`` from exports of the pretrained models (``fleet eval
--export``) and opened from disk. Every request that is not the file itself fails the test, as
does any console error. Skipped only where Chromium is not installed (``.ci/run`` installs
Debian's ``chromium``; Playwright never downloads a browser of its own here).
"""

from __future__ import annotations

import io
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from view_helpers import hover_export, pretrained_export

from fleet.cli import main
from fleet.view import CHROMIUM_ARGS, view_data, view_html, write_view
from fleet.view.page import csp_hash

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).is_file():
    pytest.skip(
        f"Debian's chromium is not installed ({CHROMIUM} is missing; apt-get install -y "
        "chromium, as .ci/run does)",
        allow_module_level=True,
    )

from PIL import Image  # noqa: E402  (matplotlib's own dependency)
from playwright.sync_api import Browser, Page, sync_playwright  # noqa: E402

pytestmark = pytest.mark.slow  # a browser start and software WebGL: seconds per page

BACKGROUND = (0x1D, 0x26, 0x33)  # the page's background, viewer.js BACKGROUND
TOL = 1e-6  # cells
#: move the time slider to each step as a user would (its input event); what is drawn then
SWEEP = """(steps) => steps.map((t) => {
  const slider = document.getElementById('step');
  slider.value = t;
  slider.dispatchEvent(new Event('input'));
  return {step: fleetView.summary().step, markers: fleetView.markers(),
          inspected: fleetView.inspected()};
})"""
#: at each step, pick each UAV in the UAV picker (its change event); what the panel shows
PICKS = """([steps, n]) => steps.map((t) => {
  const slider = document.getElementById('step');
  slider.value = t;
  slider.dispatchEvent(new Event('input'));
  return [...Array(n).keys()].map((i) => {
    const picker = document.getElementById('uav');
    picker.value = String(i);
    picker.dispatchEvent(new Event('change'));
    const battery = document.getElementById('uav-battery');
    return {value: battery.dataset.value, text: battery.textContent,
            info: fleetView.pickedInfo()};
  });
})"""


@pytest.fixture(scope="module")
def exports(tmp_path_factory) -> dict[str, tuple[dict, Path]]:
    """name -> (export, page written by ``fleet view``) for both pretrained models."""
    tmp = tmp_path_factory.mktemp("pages")
    out = {}
    for name, episodes in (("fleet_inspection", 2), ("single_uav", 2)):
        export, traj = pretrained_export(name, episodes, tmp)
        assert main(["view", str(traj), "--quiet"]) == 0
        out[name] = (export, traj.with_suffix(".html"))
    return out


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS))
        yield b
        b.close()


class Opened:
    """A page opened from disk, with every console error and every request that left it."""

    def __init__(self, browser: Browser, path: Path) -> None:
        self.page: Page = browser.new_page(viewport={"width": 960, "height": 600})
        self.errors: list[str] = []
        self.outside: list[str] = []
        self.page.on("console", self._console)
        self.page.on("pageerror", lambda exc: self.errors.append(f"page error: {exc}"))
        self.page.route("**/*", self._route)
        self.page.goto(path.resolve().as_uri())
        self.page.wait_for_function("() => document.body.dataset.ready === '1'", timeout=30_000)

    def _console(self, msg) -> None:
        if msg.type == "error":
            self.errors.append(msg.text)

    def _route(self, route) -> None:
        if route.request.url.startswith("file:"):
            route.continue_()
        else:  # nothing may come from anywhere but the file
            self.outside.append(route.request.url)
            route.abort()

    def js(self, expr: str, arg=None):
        return self.page.evaluate(expr, arg)

    def slide_to(self, t: int) -> None:
        """Move the time slider to step ``t`` as a user would (its input event)."""
        self.page.eval_on_selector(
            "#step", "(el, t) => { el.value = t; el.dispatchEvent(new Event('input')); }", t
        )

    def close(self) -> None:
        self.page.close()


@pytest.fixture(scope="module")
def pages(exports, browser):
    """name -> the page of ``exports[name]``, opened once for the tests of this module."""
    opened = {name: Opened(browser, path) for name, (_, path) in exports.items()}
    yield opened
    for page in opened.values():
        page.close()


@pytest.fixture(params=["fleet_inspection", "single_uav"])
def opened(request, exports, pages):
    """(export, its page) at its first episode, step 0 and UAV 0."""
    page = pages[request.param]
    page.js("fleetView.setEpisode(0); fleetView.pick(0)")
    yield exports[request.param][0], page
    assert page.errors == [] and page.outside == []


def _at(seq: list, t: int):
    return seq[min(t, len(seq) - 1)]


def test_loads_offline_with_no_console_error(opened):
    _, page = opened
    page.slide_to(10)
    page.page.click("#play")
    page.page.wait_for_function("() => fleetView.summary().step > 10", timeout=10_000)
    page.page.click("#play")  # pause
    paused = page.js("fleetView.summary().step")
    page.page.wait_for_timeout(300)
    assert page.js("fleetView.summary().step") == paused
    assert page.errors == [] and page.js("fleetView.errors") == []
    assert page.outside == []


def test_counts_match_the_export(opened):
    export, page = opened
    assert page.js("fleetView.summary().episodes") == len(export["episodes"])
    for k, ep in enumerate(export["episodes"]):
        page.page.select_option("#episode", str(k))
        s = page.js("fleetView.summary()")
        assert (s["episode"], s["seed"], s["steps"]) == (k, ep["seed"], ep["steps"])
        assert s["obstacles"] == len(ep["scene"]["obstacles"])
        assert s["shapes"] == [o["shape"] for o in ep["scene"]["obstacles"]]
        assert s["points"] == len(ep["scene"]["targets"])
        assert s["uavs"] == len(ep["uavs"])
    assert page.errors == []


def test_the_slider_puts_markers_and_inspections_where_the_export_says(opened):
    """At every step (and past the end): each marker within 1e-6 cells of the exported
    position, and the points drawn as inspected exactly those inspected by then."""
    export, page = opened
    for k, ep in enumerate(export["episodes"]):
        page.js("k => fleetView.setEpisode(k)", k)
        steps = list(range(ep["steps"] + 2))
        for t, seen in zip(steps, page.js(SWEEP, steps), strict=True):
            shown = min(t, ep["steps"])
            assert seen["step"] == shown
            want = np.array([_at(u["positions"], shown) for u in ep["uavs"]])
            np.testing.assert_allclose(np.array(seen["markers"]), want, rtol=0, atol=TOL)
            inspected = {i for i, at in enumerate(ep["inspected_at"]) if at and at[0] <= shown}
            assert set(seen["inspected"]) == inspected, f"episode {k}, step {t}"
        assert len(inspected) == ep["targets_inspected"]  # at the end: all the export counts


def test_picking_a_uav_shows_its_battery_at_the_step(opened):
    """Picked in the UAV picker at every step: its battery as exported (the number shown and
    the exact value), its step, position and assigned point."""
    export, page = opened
    ep = export["episodes"][0]
    steps = list(range(ep["steps"] + 1))
    for t, row in zip(steps, page.js(PICKS, [steps, len(ep["uavs"])]), strict=True):
        for i, (u, seen) in enumerate(zip(ep["uavs"], row, strict=True)):
            want = _at(u["battery"], t)
            assert abs(float(seen["value"]) - want) <= TOL
            # the number shown is the page's value (the export's to TOL), rounded: at a
            # rounding edge such as 64.35 % the two may round apart
            assert seen["text"] == f"{100 * float(seen['value']):.1f} %"
            info = seen["info"]
            assert info["uav"] == i and info["step"] == min(t, len(u["positions"]) - 1)
            assert info["point"] == _at(u["assigned"], t)
            np.testing.assert_allclose(info["position"], _at(u["positions"], t), atol=TOL)


def test_the_ends_of_flights_are_drawn(opened):
    export, page = opened
    ep = export["episodes"][0]
    page.slide_to(0)
    early = {u["agent"] for u in ep["uavs"] if len(u["positions"]) == 1}
    assert len(page.js("fleetView.outcomes()")) == len(early)
    page.slide_to(ep["steps"])
    shown = page.js("fleetView.outcomes()")
    assert [(o["uav"], o["outcome"]) for o in shown] == [
        (i, u["outcome"]) for i, u in enumerate(ep["uavs"]) if u["outcome"]
    ]


def test_screenshot_shows_the_plant(opened):
    export, page = opened
    ep = export["episodes"][0]
    page.slide_to(ep["steps"] // 2)
    image = np.asarray(Image.open(io.BytesIO(page.page.screenshot())).convert("RGB"))
    colours = {tuple(c) for c in (image[::4, ::4] // 16).reshape(-1, 3)}
    assert len(colours) > 40, f"only {len(colours)} colours: a blank page?"
    h, w, _ = image.shape
    for o in ep["scene"]["obstacles"]:
        if o["shape"] not in ("box", "cylinder"):
            continue
        top = [o["center"][0], o["center"][1], o["center"][2] + o["sizes"][-1] / 2 - 0.05]
        x, y = (round(v) for v in page.js("p => fleetView.screenOf(p)", top))
        if not (0 <= x < w and 0 <= y < h):
            continue
        patch = image[max(y - 2, 0) : y + 3, max(x - 2, 0) : x + 3].reshape(-1, 3).astype(int)
        far = np.abs(patch - np.array(BACKGROUND)).sum(axis=1) > 60
        assert far.mean() > 0.8, f"background where the {o['kind']} at {o['center']} is drawn"


def test_landed_crashed_and_meshes_are_drawn(exports, browser, tmp_path):
    """Outcomes the policies did not fly: an export edited to hold a landing and a crash,
    and a mesh plant (its triangles as exported)."""
    export = json.loads(json.dumps(exports["fleet_inspection"][0]))
    ep = export["episodes"][0]
    ep["uavs"][0].update(outcome="landed", crash=None)
    ep["uavs"][1].update(outcome="crashed", crash="obstacle")
    write_view(tmp_path / "edited.html", export)
    page = Opened(browser, tmp_path / "edited.html")
    page.slide_to(ep["steps"])
    outcomes = {o["uav"]: o["outcome"] for o in page.js("fleetView.outcomes()")}
    assert outcomes[0] == "landed" and outcomes[1] == "crashed"
    legend = page.page.locator("#legend").inner_text()
    assert "landed" in legend and "crashed" in legend
    assert page.errors == [] and page.outside == []
    page.close()

    mesh = hover_export("mesh_plant", 3)
    write_view(tmp_path / "mesh.html", mesh)
    page = Opened(browser, tmp_path / "mesh.html")
    s = page.js("fleetView.summary()")
    obstacles = mesh["episodes"][0]["scene"]["obstacles"]
    assert s["triangles"] == [len(o.get("faces", [])) for o in obstacles]
    assert s["shapes"].count("mesh") == 4
    assert page.errors == [] and page.outside == []
    page.close()


def test_a_station_fleets_legend_shows_every_uav_without_scrolling(browser, tmp_path):
    """24 UAVs: every one has its legend entry, in three columns, all in sight in the
    legend's panel (a 960 × 600 window) before any scrolling."""
    export = hover_export("power_station", 2)
    write_view(tmp_path / "station.html", export)
    page = Opened(browser, tmp_path / "station.html")
    legend = page.page.locator("#legend")
    agents = [u["agent"] for u in export["episodes"][0]["uavs"]]
    assert len(agents) == 24
    entries = legend.locator(".uavs > div").all_inner_texts()
    assert entries == agents
    in_sight = page.js(
        "(() => { const box = document.getElementById('legend').getBoundingClientRect();"
        " return [...document.querySelectorAll('#legend .uavs > div')].map((d) => {"
        " const r = d.getBoundingClientRect();"
        " return r.top >= box.top && r.bottom <= box.bottom; }); })()"
    )
    assert in_sight == [True] * 24
    assert page.errors == [] and page.outside == []
    page.close()


# ---------------------------------------------------------------------- hostile exports
def _hostile(field: str) -> str:
    """Markup that, if it ever ran, would note ``field`` in ``window.__ran`` and retitle."""
    note = f"window.__ran=(window.__ran||[]).concat('{field}');document.title='ran'"
    return f'<img src=x onerror="{note}"><script>{note}</script>'


def _nothing_ran(page: Opened) -> None:
    assert page.js("window.__ran === undefined"), page.js("window.__ran")
    assert page.js("document.title") != "ran"
    assert page.js("document.images.length") == 0  # no markup of the file became an element
    assert page.js("document.scripts.length") == 2  # the data block and the page's own script


def _walk(page: Opened, export: dict) -> None:
    """Every episode, every UAV picked, the clock at the start and at the end."""
    for k, ep in enumerate(export["episodes"]):
        page.page.select_option("#episode", str(k))
        for i in range(len(ep["uavs"])):
            page.page.select_option("#uav", str(i))
            page.slide_to(0)
            page.slide_to(ep["steps"])


def test_a_hostile_export_runs_nothing(exports, browser, tmp_path):
    """Markup in every string the format takes (the run's names, the scene's, every
    obstacle's kind): the page shows it as text and runs none of it."""
    export = json.loads(json.dumps(exports["fleet_inspection"][0]))
    for key in ("run", "scenario", "learner", "policy"):
        export[key] = _hostile(key)
    for ep in export["episodes"]:
        ep["scene"].update(scenario=_hostile("scene"), assignment=_hostile("assignment"))
        for j, o in enumerate(ep["scene"]["obstacles"]):
            o["kind"] = _hostile(f"kind{j}")[:200]
    traj = tmp_path / "hostile.json"
    traj.write_text(json.dumps(export))
    assert main(["view", str(traj), "--quiet"]) == 0
    page = Opened(browser, traj.with_suffix(".html"))
    _walk(page, export)
    _nothing_ran(page)
    assert _hostile("scenario") in page.page.locator("#subtitle").inner_text()
    assert (
        export["episodes"][0]["scene"]["obstacles"][0]["kind"]
        in page.page.locator("#legend").inner_text()
    )
    assert page.errors == [] and page.outside == []
    page.close()


def test_strings_past_the_validation_still_run_nothing(exports, browser, tmp_path):
    """The viewer alone, without the schema: agent names, outcomes, crash kinds and kinds that
    the validation refuses, written into the page's data directly."""
    data = view_data(exports["fleet_inspection"][0])
    for ep in data["episodes"]:
        for i, u in enumerate(ep["uavs"]):
            u.update(agent=_hostile(f"agent{i}"), outcome=_hostile(f"outcome{i}"))
            u["crash"] = _hostile(f"crash{i}")
    data["meta"]["title"] = _hostile("title")
    for o in data["scenes"][0]["obstacles"]:
        o.update(kind="__proto__", shape=_hostile("shape"))
    path = tmp_path / "past.html"
    path.write_text(view_html(data))
    page = Opened(browser, path)
    _walk(page, {"episodes": data["episodes"]})
    _nothing_ran(page)
    assert page.js("document.title") == _hostile("title")
    assert _hostile("outcome0") in page.page.locator("#legend").inner_text()
    page.page.select_option("#uav", "0")
    assert page.page.locator("#uav-name").inner_text() == _hostile("agent0")
    assert page.errors == [] and page.outside == []
    page.close()


def test_the_policy_names_the_one_script_by_hash(exports, browser):
    """No 'unsafe-inline': the CSP's script hash is the sha256 of the page's one script; and
    markup set as HTML or an inline handler set as an attribute, even by a script of the page,
    is refused (Trusted Types)."""
    text = exports["fleet_inspection"][1].read_text()
    policy = re.search(r'http-equiv="Content-Security-Policy" content="([^"]+)"', text)[1]
    assert "unsafe-inline" not in policy and "unsafe-eval" not in policy
    scripts = re.findall(r"<script>(.*?)</script>", text, re.S)
    assert len(scripts) == 1 and f"script-src {csp_hash(scripts[0])};" in policy
    page = Opened(browser, exports["fleet_inspection"][1])
    threw = page.js(
        "(() => { try { document.body.innerHTML += '<b>x</b>'; return false; }"
        " catch (e) { return e instanceof TypeError; } })()"
    )
    assert threw
    refused = page.js(
        "(() => { const i = document.createElement('img');"
        " try { i.setAttribute('onerror', \"window.__ran = ['attribute']\"); }"
        " catch (e) { return e instanceof TypeError; }"
        " i.src = 'data:,not an image'; document.body.append(i); return false; })()"
    )
    page.page.wait_for_timeout(300)
    assert refused and page.js("window.__ran === undefined")
    assert len(page.errors) == 2 and all("requires 'Trusted" in e for e in page.errors)
    assert page.outside == []
    page.close()
