"""Plugins: new plants' layout generators and wind models, from other packages or files.

Two kinds of plugin, each a plain Python callable looked up by name:

========  ==================  ===============================================================
kind      entry-point group   in a scenario file
========  ==================  ===============================================================
layout    ``fleet.layouts``   ``layout: {plugin: NAME or module:function, params: {...}}``
wind      ``fleet.wind``      ``wind: {model: NAME or module:factory, params: {...}}``
========  ==================  ===============================================================

A NAME is looked up in one plain registry per kind: the built-ins (:data:`BUILTIN_LAYOUTS`,
:data:`BUILTIN_WIND`, which win on a clash) and the entry points installed in the group;
``module:attr`` is imported directly. ``fleet scenarios list`` prints the registry. ``params``
are the plugin's keyword arguments, checked against its signature when the scenario is loaded;
a ``file`` or ``*_file`` string in them is a path relative to the scenario file (stored
absolute).

**Layout generator** ``generate(scenario, rng, **params) -> LayoutResult`` (the result type is
:class:`fleet.envs.layout.LayoutResult`, importable from here too). Called once per
episode draw with the env's ``numpy.random.Generator`` (draw everything from it: the same seed
gives the same layout). It returns the episode's obstacles *beyond* ``obstacles.fixed`` (those
are always there, and their clearance grid is cached) and optionally candidate target points
(M, 3). With candidates, targets are chosen among them (snapped to cell centres) instead of
from ``targets.region``, under the same rules: clearance, ``near_structures``,
``min_start_distance``, reachable from the starts (``targets.points`` still win). A draw that
cannot be certified solvable is drawn again (up to 100 times). The built-in ``random`` draws
``obstacles.random``; a plugin can call :func:`fleet.envs.layout.random_obstacles` too.

**Wind model** ``factory(scenario, **params) -> model``, built once per env (and curriculum
stage). The model has

- ``reset(rng) -> state``: the episode's own state (anything), drawn after the layout;
- ``model(positions, t, state) -> wind``: wind vectors (N, 3) in km/h at ``positions`` (N, 3)
  (all UAVs at once: no per-UAV Python loop, it runs every step) at step ``t``; it must not
  modify ``positions``;
- optionally ``reference(state) -> (3,)``: the vector ``env.scene()`` reports (default: the
  wind at the world's centre at ``wind.reference_height``).

A class whose ``__init__(self, scenario, **params)`` sets it up is such a factory. The scenario's
``wind.gusts`` (Ornstein–Uhlenbeck) are added on top of every model and ``wind.drift_gain``
turns the wind into drift; the built-in ``power_law`` reads the other ``wind:`` keys.

**Errors.** A plugin that cannot be found or imported, does not take the given params, raises,
or returns something of the wrong type or shape, raises :class:`PluginError` (a
:class:`~fleet.envs.schema.ScenarioError`): one line naming the file, the key and the plugin, e.g.
``plant.yaml: layout.plugin: layout 'pipe_rack' (my_pkg:pipe_rack) returned targets of shape
(4, 2), expected (M, 3)``; the CLI prints it and exits with code 2.

Working examples: ``examples/plugin_package/`` (a package with a ``pipe_rack`` layout and a
``valley`` wind in both entry-point groups) and README "Writing your own plant".
"""

from __future__ import annotations

import functools
import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Literal, Protocol

import numpy as np

from .geometry import Obstacle
from .layout import LayoutResult, generate_layout
from .schema import Scenario, ScenarioError
from .wind import GustyWind

__all__ = [
    "BUILTIN_LAYOUTS",
    "BUILTIN_WIND",
    "LAYOUT_GROUP",
    "WIND_GROUP",
    "CheckedLayout",
    "CheckedWind",
    "LayoutGenerator",
    "LayoutResult",
    "Plant",
    "PluginError",
    "PluginInfo",
    "WindFactory",
    "WindModel",
    "dry_run",
    "find",
    "load",
    "plugin_errors",
    "registry",
    "resolve_layout",
    "resolve_plant",
    "resolve_wind",
]

Kind = Literal["layout", "wind"]
LAYOUT_GROUP = "fleet.layouts"
WIND_GROUP = "fleet.wind"

#: built-in layout generators, by name (the registry's first entries)
BUILTIN_LAYOUTS: dict[str, str] = {"random": "fleet.envs.layout:random_layout"}
#: built-in wind model factories, by name
BUILTIN_WIND: dict[str, str] = {
    "power_law": "fleet.envs.wind:PowerLawWind",
    "field": "fleet.envs.wind:FieldWind",
}

_GROUPS: dict[str, tuple[str, dict[str, str]]] = {
    "layout": (LAYOUT_GROUP, BUILTIN_LAYOUTS),
    "wind": (WIND_GROUP, BUILTIN_WIND),
}
_WORD = {"layout": "layout", "wind": "wind model"}


# ---------------------------------------------------------------- the protocol
class LayoutGenerator(Protocol):
    def __call__(
        self, scenario: Scenario, rng: np.random.Generator, **params: Any
    ) -> LayoutResult: ...


class WindModel(Protocol):
    """A scenario's wind model (see the module docstring)."""

    def reset(self, rng: np.random.Generator) -> Any: ...

    def __call__(self, positions: np.ndarray, t: int, state: Any) -> np.ndarray: ...


class WindFactory(Protocol):
    def __call__(self, scenario: Scenario, **params: Any) -> WindModel: ...


class PluginError(ScenarioError):
    """A plugin cannot be found or loaded, rejects its params, raises, or returns something
    wrong. ``str(err)`` is one line: ``file: key: <kind> '<name>' (<target>) <problem>``."""


# ---------------------------------------------------------------- the registry
@dataclass(frozen=True)
class PluginInfo:
    """One registry entry: ``name`` resolves to ``target`` (``module:attr``), from ``origin``
    (``built-in``, the distribution that declares the entry point, or ``module:attr``)."""

    kind: Kind
    name: str
    target: str
    origin: str

    @property
    def label(self) -> str:
        """How messages name it: ``layout 'pipe_rack' (my_pkg:pipe_rack)``."""
        where = "" if self.target == self.name else f" ({self.target})"
        return f"{_WORD[self.kind]} '{self.name}'{where}"


@functools.cache
def registry(kind: Kind) -> dict[str, PluginInfo]:
    """Every registered plugin of ``kind`` by name: the built-ins, then the installed entry
    points (a built-in name, or a name seen before, is not replaced)."""
    group, builtins = _GROUPS[kind]
    out = {name: PluginInfo(kind, name, target, "built-in") for name, target in builtins.items()}
    for ep in sorted(entry_points(group=group), key=lambda e: e.name):
        if ep.name not in out:
            dist = getattr(ep, "dist", None)
            origin = f"{dist.name} {dist.version}" if dist is not None else "entry point"
            out[ep.name] = PluginInfo(kind, ep.name, ep.value, origin)
    return out


def find(kind: Kind, name: str) -> PluginInfo:
    """The registry entry for ``name`` (``module:attr`` is its own entry); ``LookupError``
    with one line when there is none."""
    if ":" in name:
        return PluginInfo(kind, name, name, "module:attr")
    known = registry(kind)
    if name not in known:
        raise LookupError(
            f"unknown {_WORD[kind]} '{name}' (registered: {', '.join(known)}; "
            f"or give module:{'function' if kind == 'layout' else 'factory'})"
        )
    return known[name]


@functools.cache
def load(target: str) -> Callable[..., Any]:
    """Import ``module:attr`` (``attr`` may be dotted); ``ImportError`` with one line."""
    module_name, _, attr = target.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as exc:  # a broken plugin module: any error, one line
        raise ImportError(f"cannot import '{module_name}' ({_one_line(exc)})") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ImportError(f"module '{module_name}' has no attribute '{attr}'") from None
    if not callable(obj):
        raise ImportError(f"'{target}' is a {type(obj).__name__}, not a callable")
    return obj


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _keys(kind: Kind) -> tuple[str, str]:
    return ("layout.plugin", "layout.params") if kind == "layout" else ("wind.model", "wind.params")


def _resolve(scn: Scenario, kind: Kind) -> tuple[PluginInfo, Callable[..., Any]]:
    name = scn.layout.plugin if kind == "layout" else scn.wind.model
    params = scn.layout.params if kind == "layout" else scn.wind.params
    name_key, params_key = _keys(kind)
    try:
        info = find(kind, name)
        fn = load(info.target)
    except (LookupError, ImportError) as exc:
        raise PluginError(scn.source, name_key, str(exc)) from None
    try:
        signature = inspect.signature(fn)
    except (TypeError, ValueError):  # no introspectable signature: the call will tell
        return info, fn
    leading = (None, None) if kind == "layout" else (None,)  # (scenario, rng) / (scenario,)
    try:
        signature.bind(*leading, **params)
    except TypeError as exc:
        raise PluginError(scn.source, params_key, f"{info.label}: {exc}") from None
    return info, fn


# ---------------------------------------------------------------- layouts
class CheckedLayout:
    """``layout(rng) -> LayoutResult``: a plugin generator bound to its scenario and params,
    its exceptions and results turned into :class:`PluginError`."""

    def __init__(self, scn: Scenario, info: PluginInfo, fn: Callable[..., Any]) -> None:
        self.scenario, self.info, self.fn = scn, info, fn

    def _error(self, problem: str) -> PluginError:
        return PluginError(self.scenario.source, "layout.plugin", f"{self.info.label} {problem}")

    def __call__(self, rng: np.random.Generator) -> LayoutResult:
        try:
            out = self.fn(self.scenario, rng, **self.scenario.layout.params)
        except ScenarioError:
            raise
        except Exception as exc:
            raise self._error(f"raised {_one_line(exc)}") from exc
        return self.check(out)

    def check(self, out: Any) -> LayoutResult:
        if not isinstance(out, LayoutResult):
            raise self._error(
                f"returned a {type(out).__name__}, expected a fleet.envs.plugins.LayoutResult"
            )
        try:
            obstacles = list(out.obstacles)
        except TypeError:
            raise self._error(
                f"returned obstacles of type {type(out.obstacles).__name__}, "
                "expected a list of Obstacle"
            ) from None
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, Obstacle):
                raise self._error(
                    f"returned obstacles[{i}] of type {type(ob).__name__}, "
                    "expected fleet.envs.geometry.Obstacle"
                )
        if out.targets is None:
            return LayoutResult(obstacles, None)
        try:
            targets = np.asarray(out.targets, dtype=float)
        except (TypeError, ValueError):
            raise self._error("returned targets that are not an (M, 3) array of numbers") from None
        if targets.ndim != 2 or targets.shape[1] != 3 or len(targets) == 0:
            raise self._error(
                f"returned targets of shape {targets.shape}, expected (M, 3) with M >= 1"
            )
        if not np.isfinite(targets).all():
            raise self._error("returned non-finite targets")
        return LayoutResult(obstacles, targets)


def resolve_layout(scn: Scenario) -> Callable[[np.random.Generator], LayoutResult]:
    """The scenario's layout generator as ``layout(rng) -> LayoutResult`` (built-ins as they
    are, plugins checked)."""
    info, fn = _resolve(scn, "layout")
    if info.origin == "built-in":
        return functools.partial(fn, scn, **scn.layout.params)
    return CheckedLayout(scn, info, fn)


# ---------------------------------------------------------------- wind
class CheckedWind:
    """A plugin wind model whose exceptions and results become :class:`PluginError`."""

    def __init__(self, model: Any, scn: Scenario, info: PluginInfo) -> None:
        self.model, self.source, self.info = model, scn.source, info
        if callable(getattr(model, "reference", None)):
            self.reference = self._reference

    def _error(self, problem: str) -> PluginError:
        return PluginError(self.source, "wind.model", f"{self.info.label} {problem}")

    def reset(self, rng: np.random.Generator) -> Any:
        try:
            return self.model.reset(rng)
        except Exception as exc:
            raise self._error(f"reset raised {_one_line(exc)}") from exc

    def _reference(self, state: Any) -> np.ndarray:
        try:
            out = np.asarray(self.model.reference(state), dtype=float)
        except Exception as exc:
            raise self._error(f"reference raised {_one_line(exc)}") from exc
        if out.shape != (3,):
            raise self._error(f"reference returned shape {out.shape}, expected (3,)")
        return out

    def __call__(self, positions: np.ndarray, t: int, state: Any) -> np.ndarray:
        try:
            out = self.model(positions, t, state)
        except Exception as exc:
            raise self._error(f"raised {_one_line(exc)}") from exc
        if not isinstance(out, np.ndarray) or out.dtype.kind != "f":
            try:
                out = np.asarray(out, dtype=float)
            except (TypeError, ValueError):
                raise self._error(
                    f"returned a {type(out).__name__}, expected an (N, 3) array"
                ) from None
        if out.shape != positions.shape:
            raise self._error(
                f"returned wind of shape {out.shape} for positions of shape "
                f"{positions.shape}, expected {positions.shape}"
            )
        if not np.isfinite(out).all():
            raise self._error("returned non-finite wind")
        return out


def resolve_wind(scn: Scenario) -> GustyWind:
    """The scenario's wind model, built, with the gusts on top (what the env calls)."""
    info, factory = _resolve(scn, "wind")
    name_key, params_key = _keys("wind")
    try:
        model = factory(scn, **scn.wind.params)
    except ScenarioError:
        raise
    except Exception as exc:
        # a ValueError from a factory is a message for the user; anything else is a crash
        problem = str(exc) if isinstance(exc, ValueError) else f"raised {_one_line(exc)}"
        key = params_key if scn.wind.params else name_key
        raise PluginError(scn.source, key, f"{info.label}: {problem}") from exc
    if not callable(getattr(model, "reset", None)) or not callable(model):
        what = "no reset(rng) method" if callable(model) else "no __call__(positions, t, state)"
        raise PluginError(
            scn.source, name_key, f"{info.label} built a {type(model).__name__}, which has {what}"
        )
    if info.origin != "built-in":
        model = CheckedWind(model, scn, info)
    return GustyWind(model, scn)


# ---------------------------------------------------------------- a scenario's plant
@dataclass(frozen=True)
class Plant:
    """A scenario's resolved plugins: ``layout(rng) -> LayoutResult`` and the wind (a
    :class:`fleet.envs.wind.GustyWind`: ``reset(rng)``, ``step(state, rng)``,
    ``wind(positions, t, state)``)."""

    layout: Callable[[np.random.Generator], LayoutResult]
    wind: GustyWind


def resolve_plant(scn: Scenario) -> Plant:
    """Resolve ``scn``'s layout generator and wind model (raises :class:`PluginError`)."""
    return Plant(layout=resolve_layout(scn), wind=resolve_wind(scn))


def plugin_errors(scn: Scenario) -> list[ScenarioError]:
    """Problems resolving ``scn``'s plugins (found, importable, params accepted, the wind
    model builds); empty when both resolve. Nothing is drawn: see :func:`dry_run`."""
    errors: list[ScenarioError] = []
    for resolve in (resolve_layout, resolve_wind):
        try:
            resolve(scn)
        except ScenarioError as err:
            errors.append(err)
    return errors


def dry_run(scn: Scenario, seed: int = 0) -> list[ScenarioError]:
    """Build one episode of ``scn`` and of each curriculum stage (layout, then the wind at
    the starts and targets) and return what went wrong: plugins that raise or return bad
    shapes, layouts that cannot be made solvable."""
    stages = [scn] + [scn.at_stage(i) for i in range(len(scn.curriculum.stages))]
    errors: list[ScenarioError] = []
    for i, staged in enumerate(stages):
        try:
            plant = resolve_plant(staged)
            rng = np.random.default_rng(seed)
            layout = generate_layout(staged, rng, plant.layout)
            state = plant.wind.reset(rng)
            plant.wind(np.vstack([layout.starts, layout.targets]), 0, state)
        except ScenarioError as err:
            if i > 0:
                err = type(err)(err.source, err.key, f"(curriculum stage {i - 1}) {err.problem}")
            if str(err) not in {str(e) for e in errors}:
                errors.append(err)
    return errors
