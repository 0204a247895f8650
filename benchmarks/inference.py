"""Onboard inference: microseconds per decision of a trained Q-network, torch vs onnxruntime.

A benchmark, not a test: it prints a markdown table and never fails on time.

One decision is one call that picks the actions of a fleet of N UAVs from their observations
(batch 1): torch through fleet's greedy policy (:class:`fleet.policy.GreedyPolicy`: the masks,
the Q-network's fast path, the argmax, exactly what ``fleet eval`` flies), onnxruntime through
the graph ``fleet export --onnx`` writes (the same masks and argmax in the graph), on one
thread each. N = 1 is the pretrained ``single_uav`` model; N = 16 is ``fleet_inspection``'s
network (2 x 256, dueling, its masks) built for 16 UAVs with untrained weights (the time does
not depend on the weights). Set against the 0.35 ms per decision measured on a Crazyflie-class
board ("Collision Avoidance and Navigation for a Quadrotor Swarm Using End-to-end DRL",
ICRA 2024). Before timing, the ONNX graph is checked against torch on 10,000 recorded
observations of ``fleet_inspection`` (the largest Q-value difference and the argmax).

Needs the ``field`` extra (onnx, onnxruntime).

Usage::

    python benchmarks/inference.py            # about 20 s
    python benchmarks/inference.py --quick    # about 5 s
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ANCHOR_US = 350.0  # µs per decision, Crazyflie-class board (ICRA 2024)


def _fleet_net(n_agents: int):
    """fleet_inspection's network and masks, built for ``n_agents`` UAVs (untrained)."""
    from fleet.algorithms import make_qnet
    from fleet.envs import InspectionEnv
    from fleet.envs.scenario import load_scenario, scenario_from_dict
    from fleet.policy import action_mask
    from fleet.settings import resolve_settings

    base = load_scenario("fleet_inspection")
    data = base.model_dump(mode="json", exclude={"source"})
    data["uavs"] = {**data["uavs"], "count": n_agents, "separation": 2.0}
    data["uavs"]["start"] = {"low": [3.0, 3.0, 2.0], "high": [20.0, 97.0, 8.0]}
    scenario = scenario_from_dict(data)
    slices = InspectionEnv(scenario).obs_slices
    cfg = resolve_settings(base, {}).dqn_config()
    torch.manual_seed(0)
    qnet = make_qnet(slices.dim, 27, n_agents, cfg, action_mask=action_mask(scenario, slices))
    return qnet.eval(), slices.dim


def _time(fn, seconds: float) -> float:
    """Median µs of one call of ``fn`` over batches filling about ``seconds``."""
    for _ in range(20):
        fn()
    per_batch, batch, samples = [], 50, []
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline or len(samples) < 5:
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - t0) / batch * 1e6)
    per_batch.extend(samples)
    return float(np.median(per_batch))


def _row(label: str, qnet, obs_dim: int, n: int, seconds: float, folder: Path) -> list[str]:
    from fleet.field.onnx_export import export_onnx, onnx_session
    from fleet.policy import greedy_policy

    policy = greedy_policy(qnet)
    obs = (np.random.default_rng(0).random((1, n, obs_dim)) > 0.5).astype(np.float32) * 0.5
    path = export_onnx(qnet, folder / f"{label}.onnx", obs_dim, n)
    session = onnx_session(path)
    t_torch = _time(lambda: policy(obs), seconds)
    t_onnx = _time(lambda: session.run(None, {"observation": obs}), seconds)
    return [
        label,
        str(n),
        f"{t_torch:.0f}",
        f"{t_onnx:.0f}",
        f"{t_torch / n:.1f}",
        f"{t_onnx / n:.1f}",
        f"{t_onnx / ANCHOR_US:.2f}",
    ]


def _parity(decisions: int) -> str:
    from fleet.field.onnx_export import export_onnx, onnx_session, parity, recorded_observations
    from fleet.pretrained import pretrained_run
    from fleet.runs import load_run

    run = load_run(pretrained_run("fleet_inspection"))
    with tempfile.TemporaryDirectory() as tmp:
        path = export_onnx(run.qnet, Path(tmp) / "q.onnx", run.dims["obs_dim"], 4)
        check = parity(run.qnet, onnx_session(path), recorded_observations(run, decisions))
    return (
        f"parity on {check['decisions']:,} recorded fleet_inspection decisions: max |Δq| "
        f"{check['max_abs_error']:.2e}, argmax differs on {check['mismatches']} of "
        f"{check['compared']:,} with a top-two gap > 1e-5"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter timings, 2,000 obs")
    args = parser.parse_args(argv)
    seconds = 0.5 if args.quick else 2.0
    torch.set_num_threads(1)
    import onnxruntime
    from machine import machine_line

    from fleet.pretrained import pretrained_run
    from fleet.runs import load_run

    print(
        machine_line(
            f"torch {torch.__version__} (1 thread), onnxruntime "
            f"{onnxruntime.__version__} (1 thread)"
        )
    )
    print(_parity(2000 if args.quick else 10_000))
    print()
    single = load_run(pretrained_run("single_uav"))
    fleet16, dim16 = _fleet_net(16)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        rows.append(_row("single_uav", single.qnet, single.dims["obs_dim"], 1, seconds, folder))
        rows.append(_row("fleet_inspection x16", fleet16, dim16, 16, seconds, folder))
    head = [
        "network",
        "UAVs",
        "torch µs / decision",
        "onnxruntime µs / decision",
        "torch µs / UAV",
        "onnxruntime µs / UAV",
        "onnxruntime / 0.35 ms anchor",
    ]
    print("| " + " | ".join(head) + " |")
    print("|:---|" + "---:|" * (len(head) - 1))
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print(f"\nanchor: {ANCHOR_US:.0f} µs per decision on a Crazyflie-class board (ICRA 2024)")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
