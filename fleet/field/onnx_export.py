"""``fleet export RUN_DIR --onnx FILE``: a run's Q-network and its action masks as one ONNX graph.

The graph takes ``observation`` ``(B, N, D)`` float32 (B decisions of the fleet's N UAVs) and
gives ``q`` ``(B, N, 27)`` float32, the Q-values with the actions the observation rules out at
``MASKED_Q`` (-1e6), exactly as the run's :meth:`fleet.algorithms.QNet.q_values` gives them,
and ``action`` ``(B, N)`` int64, their argmax: the plain greedy policy. The masks are the
ones the run applies (``mask_blocked``: the ``occupancy`` slice; ``mask_teammates``: moves
ending near a listed teammate), rewritten here with operators every ONNX runtime has
(comparisons, a matrix product that scatters the 26 moves onto the 27 actions). The greedy
tie-break rules (``training.greedy``) are not in the graph: a run that flies one gets
``fleet.load_policy`` for its exact actions, and the export says so.

Needs the ``field`` extra (``pip install "fleet-inspect[field]"``: onnx, onnxruntime). The
graph is written with torch's TorchScript-based exporter (``dynamo=False``), which needs no
``onnxscript``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from fleet.algorithms import ActionMask, QNet
from fleet.algorithms.qnet import MASKED_Q
from fleet.collect import Collector
from fleet.envs import N_ACTIONS
from fleet.evaluate import eval_seed
from fleet.runs import LoadedRun

OPSET = 17
INPUT, OUTPUTS = "observation", ("q", "action")


def _scatter(actions: tuple[int, ...]) -> Tensor:
    """``(M, A)`` 0/1: row j puts column j of a per-move quantity onto action ``actions[j]``."""
    out = torch.zeros(len(actions), N_ACTIONS)
    out[torch.arange(len(actions)), torch.tensor(actions)] = 1.0
    return out


class ExportedPolicy(nn.Module):
    """The run's Q-network with its masks in exportable operators (see the module)."""

    def __init__(self, qnet: QNet) -> None:
        super().__init__()
        self.qnet = qnet
        self.mask: ActionMask | None = qnet.action_mask
        if self.mask is not None:
            self.register_buffer("occupancy_scatter", _scatter(self.mask.actions))
            mates = self.mask.teammates
            if mates is not None:
                self.register_buffer("teammate_scatter", _scatter(mates.actions))
                self.register_buffer("ends", torch.tensor(mates.ends, dtype=torch.float32))

    def blocked(self, obs: Tensor) -> Tensor | None:
        """``(B, N, A)`` bool: the same actions as ``ActionMask.blocked``."""
        m = self.mask
        if m is None:
            return None
        hits = torch.zeros((*obs.shape[:-1], N_ACTIONS), dtype=obs.dtype)
        if m.occupancy:
            occupied = (obs[..., m.start : m.stop] > 0.5).to(obs.dtype)
            hits = hits + occupied @ self.occupancy_scatter
        t = m.teammates
        if t is not None:
            nb = obs[..., t.start : t.start + t.size * t.k]
            nb = nb.reshape(obs.shape[0], obs.shape[1], t.k, t.size)
            here = nb[..., t.offset : t.offset + 3] * t.scale
            ahead = here + nb[..., t.move : t.move + 3] * t.step
            ends = self.ends[:, None, :]
            r2 = t.radius * t.radius
            near = ((ends - here.unsqueeze(-3)).square().sum(-1) < r2) | (
                (ends - ahead.unsqueeze(-3)).square().sum(-1) < r2
            )
            present = (nb[..., t.present] > 0.5).unsqueeze(-2)
            hit = (near & present).to(obs.dtype).amax(-1)  # (B, N, M)
            hits = hits + hit @ self.teammate_scatter
        return hits > 0.5

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        q = self.qnet.q_values(obs, blocked=torch.zeros(1, dtype=torch.bool))
        blocked = self.blocked(obs)
        if blocked is not None:
            q = torch.where(blocked, torch.full_like(q, MASKED_Q), q)
        return q, q.argmax(dim=-1)


def export_onnx(qnet: QNet, path: Path | str, obs_dim: int, n_agents: int) -> Path:
    """Write ``qnet`` with its masks (:class:`ExportedPolicy`) to ``path`` as ONNX, batch
    dimension dynamic; returns the path."""
    path = Path(path)
    if path.parent != Path():
        path.parent.mkdir(parents=True, exist_ok=True)
    module = ExportedPolicy(qnet).eval()
    example = torch.zeros(2, n_agents, obs_dim)
    with torch.no_grad():
        torch.onnx.export(
            module,
            (example,),
            str(path),
            input_names=[INPUT],
            output_names=list(OUTPUTS),
            dynamic_axes={INPUT: {0: "batch"}, "q": {0: "batch"}, "action": {0: "batch"}},
            opset_version=OPSET,
            dynamo=False,
        )
    return path


def onnx_session(path: Path | str):
    """An onnxruntime session of an exported graph, on the CPU, one thread (onboard-like)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def recorded_observations(run: LoadedRun, decisions: int, n_envs: int = 8) -> np.ndarray:
    """``(M, N, D)`` observations (M * N >= ``decisions``) recorded while the run's greedy
    policy flies its evaluation plants (``fleet eval``'s seeds, in order), one row per env copy
    and step (a finished UAV's row keeps its last observation)."""
    scenario = run.scenario.final
    policy = run.policy(None, scenario)
    rows: list[np.ndarray] = []
    per_row = scenario.n_agents

    def recording(obs: np.ndarray) -> np.ndarray:
        rows.extend(obs.copy())
        return policy(obs)

    first = 0
    while len(rows) * per_row < decisions:
        seeds = [eval_seed(run.seed, k) for k in range(first, first + n_envs)]
        Collector.for_episodes(scenario, seeds, n_envs).play(recording)
        first += n_envs
    need = -(-decisions // per_row)
    return np.stack(rows[:need])


def parity(qnet: QNet, session, observations: np.ndarray, tie: float = 1e-5) -> dict[str, float]:
    """Set the graph's Q-values and actions against torch's on ``observations`` ``(M, N, D)``:
    the largest |difference| of the Q-values, and how many argmaxes differ where the top two
    values differ by more than ``tie`` (``mismatches``) out of ``compared``."""
    x = np.ascontiguousarray(observations, dtype=np.float32)
    with torch.no_grad():
        q_torch = qnet.q_values(torch.from_numpy(x)).numpy()
    q_onnx, a_onnx = session.run(None, {INPUT: x})
    top2 = np.sort(q_torch, axis=-1)[..., -2:]
    clear = (top2[..., 1] - top2[..., 0]) > tie
    mismatches = int(((a_onnx != q_torch.argmax(-1)) & clear).sum())
    return {
        "max_abs_error": float(np.abs(q_onnx - q_torch).max()),
        "compared": int(clear.sum()),
        "mismatches": mismatches,
        "decisions": int(np.prod(x.shape[:2])),
    }
