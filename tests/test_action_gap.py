"""Action-gap learning (``dqn.action_gap``): advantage learning and its persistent form, on the
DQN learner and the VDN / QMIX learners, against the operators' fixed points.

The test problem has two states and two actions, γ = 0.9:

- in ``s0`` action 0 pays 1 and ends; action 1 pays 0 and leads to ``s1``;
- in ``s1`` action 0 pays 0 and ends; action 1 pays 1 and ends.

Its optimal values: ``Q*(s0) = (1, 0.9)`` (a near-tie, gap 0.1) and ``Q*(s1) = (0, 1)``. With
α = 0.5 advantage learning's fixed point is ``Q(s0, 1) = 0.8`` and ``Q(s1, 0) = -1``: each gap
times ``1 / (1 - α) = 2``, the best actions unchanged. Persistent advantage learning keeps
``Q(s0, 1) = 0.9``: action 1 is the best one again at the state it leads to, so its gap there is
0 and the smaller gap is not subtracted; at ``s1`` (terminal transitions) it is AL.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from fleet.algorithms import DQNConfig, DQNLearner, Transitions
from fleet.algorithms.action_gap import agent_correction
from fleet.algorithms.mixing import MixerLearner, TeamTransitions

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ALPHA, GAMMA = 0.5, 0.9
S0, S1 = torch.tensor([1.0, 0.0]), torch.tensor([0.0, 1.0])
CFG = DQNConfig(
    hidden=(),
    gamma=GAMMA,
    lr=0.05,
    batch_size=64,
    buffer_size=64,
    learning_starts=0,
    loss="l2",
    grad_clip=None,
    tau=0.2,
    double_dqn=False,
    action_gap_alpha=ALPHA,
)
#: the test problem's optimal values, Q*(s0) and Q*(s1)
Q_STAR = torch.tensor([[1.0, 0.9], [0.0, 1.0]])
#: (state, action, reward, next state, terminated) of the test problem
MOVES = [
    (S0, 0, 1.0, S0, True),
    (S0, 1, 0.0, S1, False),
    (S1, 0, 0.0, S1, True),
    (S1, 1, 1.0, S1, True),
]


def _transitions(copies: int = 16) -> Transitions:
    rows = MOVES * copies
    k = len(rows)
    terminated = torch.tensor([[r[4]] for r in rows])
    return Transitions(
        obs=torch.stack([r[0] for r in rows]).unsqueeze(1),
        action=torch.tensor([[r[1]] for r in rows]),
        reward=torch.tensor([[r[2]] for r in rows]),
        next_obs=torch.stack([r[3] for r in rows]).unsqueeze(1),
        discount=torch.where(terminated, 0.0, GAMMA),
        steps=torch.ones(k, 1, dtype=torch.int64),
        terminated=terminated,
        truncated=torch.zeros(k, 1, dtype=torch.bool),
        mask=torch.ones(k, 1, dtype=torch.bool),
    )


def _learner(kind: str, learner: str) -> DQNLearner:
    cfg = dataclasses.replace(CFG, action_gap=kind)
    if learner == "dqn":
        agent = DQNLearner(2, 2, 1, cfg, seed=0)
        agent.add(_transitions())
        return agent
    agent = MixerLearner(2, 2, 1, 2, cfg, mixer=learner, seed=0)
    t = _transitions()
    agent.add(TeamTransitions(t, t.obs[:, 0], t.next_obs[:, 0]))  # the state: the one obs
    return agent


def _values(agent: DQNLearner, learner: str) -> torch.Tensor:
    """(2 states, 2 actions): the learned value (the team value for VDN / QMIX)."""
    obs = torch.stack([S0, S1]).unsqueeze(1)
    if learner == "dqn":
        return agent.qnet.q_values(obs)[:, 0]
    mask = torch.ones(2, 1, dtype=torch.bool)
    return torch.stack(
        [agent.team_q(obs, torch.full((2, 1), a), mask, obs[:, 0]) for a in (0, 1)], dim=-1
    )


def _trained(kind: str, learner: str, updates: int = 400) -> torch.Tensor:
    agent = _learner(kind, learner)
    for _ in range(updates):
        agent.update()
    return _values(agent, learner)


@pytest.mark.parametrize("learner", ["dqn", "vdn", "qmix"])
def test_advantage_learning_multiplies_the_gap_and_keeps_the_best_action(learner):
    al = _trained("al", learner)
    torch.testing.assert_close(al, torch.tensor([[1.0, 0.8], [-1.0, 1.0]]), atol=0.03, rtol=0)
    gap = lambda q: q.max(dim=-1).values - q.min(dim=-1).values  # noqa: E731
    torch.testing.assert_close(gap(al), gap(Q_STAR) / (1 - ALPHA), atol=0.05, rtol=0)
    assert al.argmax(dim=-1).tolist() == Q_STAR.argmax(dim=-1).tolist() == [0, 1]


@pytest.mark.parametrize("learner", ["dqn", "qmix"])
def test_without_an_operator_the_values_are_the_optimal_ones(learner):
    torch.testing.assert_close(_trained("none", learner), Q_STAR, atol=0.02, rtol=0)


@pytest.mark.parametrize("learner", ["dqn", "vdn", "qmix"])
def test_persistent_advantage_learning_keeps_an_action_that_stays_best(learner):
    """Action 1 in s0 leads to s1, where action 1 is best: PAL leaves its value at the Bellman
    0.9 where AL pushes it down to 0.8; the terminal transitions of s1 are AL's."""
    pal = _trained("pal", learner)
    torch.testing.assert_close(pal, torch.tensor([[1.0, 0.9], [-1.0, 1.0]]), atol=0.03, rtol=0)


def test_the_correction_is_the_operators_term():
    q_here = torch.tensor([[[1.0, 0.9, -1.0e6]]])  # the third action masked
    q_next = torch.tensor([[[0.2, 0.7, 0.1]]])
    action, alive = torch.tensor([[1]]), torch.tensor([[False]])
    al = agent_correction(q_here, q_next, action, alive, 0.5, "al")
    pal = agent_correction(q_here, q_next, action, alive, 0.5, "pal")
    torch.testing.assert_close(al, torch.tensor([[-0.05]]))
    torch.testing.assert_close(pal, torch.tensor([[0.0]]))  # action 1 is best next: gap 0
    ended = agent_correction(q_here, q_next, action, torch.tensor([[True]]), 0.5, "pal")
    torch.testing.assert_close(ended, al)  # no next decision: AL
    blocked_next = torch.tensor([[[0.2, -1.0e6, 0.1]]])
    kept = agent_correction(q_here, blocked_next, action, alive, 0.5, "pal")
    torch.testing.assert_close(kept, al)  # masked at s': its gap there is huge, AL's stands


@pytest.mark.parametrize("learner", ["dqn", "vdn", "qmix"])
def test_off_is_the_plain_bellman_learning_bit_for_bit(learner):
    """``action_gap: none`` and ``al`` with α = 0 give the same parameters as the default."""

    def params(kind: str, alpha: float) -> torch.Tensor:
        agent = _learner(kind, learner)
        agent.cfg = dataclasses.replace(agent.cfg, action_gap_alpha=alpha)
        for _ in range(20):
            agent.update()
        return torch.cat([p.detach().flatten() for p in agent.loss_module.parameters()])

    default = params("none", ALPHA)
    assert torch.equal(default, params("al", 0.0))
    assert not torch.equal(default, params("al", ALPHA))
