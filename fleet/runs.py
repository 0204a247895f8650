"""Finished runs as policies: load a run folder's model, evaluate it, export its flights.

Shared by ``fleet eval``, ``fleet compare`` (every run it trains is evaluated here) and
``fleet render``. A run folder is what :class:`fleet.train.Trainer` leaves: ``config.json``
(scenario and settings) and ``model.pt`` (the Q-network's weights and dims, loaded with
``torch.load(weights_only=True)``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fleet.algorithms import DQNConfig, QNet, make_qnet
from fleet.envs import ACTION_OFFSETS, InspectionEnv
from fleet.envs.scenario import Scenario
from fleet.evaluate import EvalResult, Metric, evaluate
from fleet.policy import GreedyPolicy, GreedyRule, action_mask, greedy_policy
from fleet.replay import replay
from fleet.run_io import RunError, atomic_write_bytes, load_run_config, load_saved
from fleet.settings import learner_keys
from fleet.trajectory import EXPORT_FORMAT, EXPORT_VERSION


@dataclass
class LoadedRun:
    """A finished run: its scenario and settings (config.json) and its greedy Q-network."""

    run_dir: Path
    scenario: Scenario
    settings: dict[str, Any]
    dims: dict[str, int]
    qnet: QNet
    rule: GreedyRule = field(default_factory=GreedyRule)
    """The greedy tie-breaks it was trained with and evaluates with (its ``training.greedy``;
    a run folder of before issue 24 kept them in ``dqn:`` under their old names)."""

    @property
    def seed(self) -> int:
        return int(self.settings.get("seed", 0))

    @property
    def learner(self) -> str:
        return str(self.settings.get("learner", "shared"))

    def policy(
        self, rule: GreedyRule | None = None, scenario: Scenario | None = None
    ) -> GreedyPolicy:
        """Greedy actions ``(E, N)`` for observations ``(E, N, D)`` (what training evaluates:
        :func:`fleet.policy.greedy_policy`), with the run's tie-breaks unless ``rule``, read on
        ``scenario`` (default: the run's own, whose scales turn observations into cells)."""
        scenario = scenario or self.scenario
        return greedy_policy(
            self.qnet,
            scenario,
            InspectionEnv(scenario.final).obs_slices,
            self.rule if rule is None else rule,
        )

    def check_scenario(self, scenario: Scenario, name: str) -> None:
        """Raise :class:`RunError` unless ``scenario`` has this policy's N and observation size."""
        n, want_n = scenario.n_agents, self.dims["n_agents"]
        if n != want_n:
            raise RunError(
                f"{name}: {n} UAV{'s' if n != 1 else ''}, but the policy in {self.run_dir} was "
                f"trained for {want_n}"
            )
        dim = InspectionEnv(scenario).obs_slices.dim
        if dim != self.dims["obs_dim"]:
            raise RunError(
                f"{name}: observations of {dim} values, but the policy in {self.run_dir} "
                f"expects {self.dims['obs_dim']} (other sensing settings, or a run of another "
                "fleet version)"
            )


def load_run(run_dir: Path | str) -> LoadedRun:
    """The run in ``run_dir``; :class:`RunError` (one line) when it is not a finished run."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(f"{run_dir}: not a run folder (no such folder)")
    scenario, settings = load_run_config(run_dir)
    path = run_dir / "model.pt"
    if not path.is_file():
        raise RunError(
            f"{run_dir}: no model.pt (the run has not finished; resume it with "
            f"fleet train --resume {run_dir})"
        )
    state = load_saved(path, "model")
    try:
        dims = {k: int(v) for k, v in state["dims"].items()}
        cfg = DQNConfig(**learner_keys(state["dqn"]))
        rule = GreedyRule.from_settings(settings.get("greedy") or {})
        with torch.random.fork_rng():  # initialisation draws are thrown away: keep torch's RNG
            mask = action_mask(scenario, InspectionEnv(scenario).obs_slices)
            qnet = make_qnet(
                dims["obs_dim"], dims["n_actions"], dims["n_agents"], cfg, action_mask=mask
            )
        qnet.load_state_dict(state["qnet"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise RunError(f"{path}: does not hold a usable Q-network ({exc})") from None
    qnet.eval()
    return LoadedRun(run_dir, scenario, settings, dims, qnet, rule)


def evaluate_run(
    run: LoadedRun,
    scenario: Scenario | None = None,
    episodes: int = 200,
    seed: int | None = None,
    n_envs: int = 8,
    oracle: bool = True,
    keep: int = 4,
    rule: GreedyRule | None = None,
) -> EvalResult:
    """Greedy flights of ``run``'s policy on ``scenario`` (default: the run's own, at its last
    curriculum stage), on the unseen evaluation seeds of ``seed`` (default: the run's seed,
    the same plants as the run's own final evaluation); ``rule``: greedy tie-breaks instead of
    the run's own."""
    scn = (scenario or run.scenario).final
    run.check_scenario(scn, scn.source if scenario is not None else str(run.run_dir))
    return evaluate(
        run.policy(rule, scn),
        scn,
        episodes,
        run.seed if seed is None else seed,
        n_envs=n_envs,
        keep=keep,
        oracle=oracle,
    )


def eval_payload(
    result: EvalResult, meta: dict[str, Any], metrics: dict[str, Metric] | None = None
) -> dict[str, Any]:
    """What ``eval/metrics.json`` holds: ``meta``, every metric with its interval, episodes."""
    metrics = result.metrics() if metrics is None else metrics
    return {
        **meta,
        "episodes": len(result.episodes),
        "metrics": {k: m.to_json() for k, m in metrics.items()},
        "rates": result.rates(),
        "per_episode": [
            {"seed": ep.seed, **ep.record.to_json(), "flights": [f.to_json() for f in ep.flights]}
            for ep in result.episodes
        ],
    }


def write_eval(
    out: Path, result: EvalResult, meta: dict[str, Any], title: str, shared: bool
) -> str:
    """``out/metrics.json``, ``out/table.md`` and ``out/paths.png``; returns the table text
    (its first line names the policy that flew: ``meta["policy"]``)."""
    from fleet.plots import flight_grid, kept_flights
    from fleet.report import eval_table

    out.mkdir(parents=True, exist_ok=True)
    metrics = result.metrics()
    payload = eval_payload(result, meta, metrics)
    table = eval_table(metrics, shared)
    if meta.get("policy"):
        table = f"Policy: {meta['policy']}\n\n{table}"
    atomic_write_bytes(out / "metrics.json", json.dumps(payload, indent=1).encode())
    atomic_write_bytes(out / "table.md", f"# {title}\n\n{table}\n".encode())
    flight_grid(kept_flights(result), out / "paths.png", f"greedy flights — {title}")
    return table


def trajectories(
    result: EvalResult, meta: dict[str, Any], scenario: Scenario | None = None
) -> dict[str, Any]:
    """The trajectory export of every kept episode: scene, seed, each UAV's positions, actions,
    assigned points and outcome, and ``action_offsets`` (the move of each action, in steps);
    its format is :class:`fleet.trajectory.TrajectoryExport`.

    With ``scenario`` (the one flown: a curriculum's final stage) each episode is replayed
    (:func:`fleet.replay.replay`) and also holds each UAV's ``battery`` fraction at each of its
    positions and ``inspected_at`` (for each point ``[step, uav index]`` or None); a mesh
    obstacle also holds its ``vertices`` and ``faces`` (world coordinates) where its file reads.
    """
    episodes = []
    for k, ep in enumerate(result.episodes):
        if not ep.paths:
            continue
        rec = ep.record
        replayed = replay(scenario, ep.seed, ep.actions, ep.paths) if scenario else None
        uavs = [
            {
                "agent": f"uav_{i}",
                "outcome": rec.outcomes[i],
                "crash": rec.crashes[i],
                "return": rec.returns[i],
                "energy": rec.energy[i],
                "positions": np.asarray(ep.paths[i]).tolist(),
                "actions": ep.actions[i] if ep.actions else [],
                "assigned": ep.assigned[i] if ep.assigned else [],
                **({"battery": replayed.battery[i]} if replayed else {}),
                **ep.flights[i].to_json(),
            }
            for i in range(len(rec.outcomes))
        ]
        episode = {
            "episode": k,
            "seed": ep.seed,
            "steps": rec.steps,
            "targets_inspected": rec.inspected,
            "targets": rec.targets,
            "scene": _with_meshes(ep.scene) if scenario else ep.scene,
            "uavs": uavs,
        }
        if replayed:
            episode["inspected_at"] = [list(x) if x else None for x in replayed.inspected_at]
        episodes.append(episode)
    return {
        "format": EXPORT_FORMAT,
        "version": EXPORT_VERSION,
        **meta,
        "action_offsets": ACTION_OFFSETS.astype(int).tolist(),
        "episodes": episodes,
    }


def _with_meshes(scene: dict[str, Any]) -> dict[str, Any]:
    """``scene`` with each mesh obstacle's ``vertices`` (V, 3) and ``faces`` (F, 3) added."""
    from fleet.envs.shapes import MeshError, mesh_triangles, obstacle_from_dict

    obstacles = []
    for d in scene.get("obstacles", []):
        if d.get("shape") == "mesh":
            try:
                tri = mesh_triangles(obstacle_from_dict(d)).reshape(-1, 3)
            except (MeshError, OSError):
                tri = None  # the viewer draws its bounding box
            if tri is not None:
                verts, faces = np.unique(tri.round(6), axis=0, return_inverse=True)
                d = {**d, "vertices": verts.tolist(), "faces": faces.reshape(-1, 3).tolist()}
        obstacles.append(d)
    return {**scene, "obstacles": obstacles}


def export_trajectories(
    path: Path, result: EvalResult, meta: dict[str, Any], scenario: Scenario | None = None
) -> None:
    """Write :func:`trajectories` of ``result`` to ``path`` (JSON)."""
    data = trajectories(result, meta, scenario)
    path = Path(path)
    if path.parent != Path():
        path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, json.dumps(data).encode())
