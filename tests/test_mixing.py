"""Tests of fleet.algorithms.mixing: the VDN and QMIX learners, their team transitions."""

from __future__ import annotations

import copy
import dataclasses
import io
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from fleet.algorithms import ActionMask, DQNConfig, DQNLearner, NStepAccumulator, Transitions
from fleet.algorithms.mixing import (
    MixerLearner,
    TeamNStepAccumulator,
    TeamTransitions,
)
from fleet.algorithms.qnet import MASKED_Q

pytestmark = pytest.mark.usefixtures("one_torch_thread")

D, A, S = 5, 6, 7  # observation length, actions, global state length

SMALL = DQNConfig(hidden=(32,), batch_size=32, buffer_size=2_000, learning_starts=0)
MIXERS = ["vdn", "qmix"]


def random_team(k: int, n: int, seed: int = 0) -> TeamTransitions:
    """K joint windows of N UAVs with random content (some UAVs dead, some terminated)."""
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand(k, n, generator=g) < 0.8
    terminated = (torch.rand(k, n, generator=g) < 0.2) & mask
    steps = torch.randint(1, 4, (k, n), generator=g) * mask
    agents = Transitions(
        obs=torch.randn(k, n, D, generator=g),
        action=torch.randint(0, A, (k, n), generator=g),
        reward=torch.randn(k, n, generator=g) * mask,
        next_obs=torch.randn(k, n, D, generator=g),
        discount=torch.zeros(k, n),  # not read: steps and terminated are
        steps=steps,
        terminated=terminated,
        truncated=torch.zeros(k, n, dtype=torch.bool),
        mask=mask,
    )
    return TeamTransitions(agents, torch.randn(k, S, generator=g), torch.randn(k, S, generator=g))


def make(mixer: str, n: int = 3, cfg: DQNConfig = SMALL, **kwargs) -> MixerLearner:
    return MixerLearner(D, A, n, S, cfg, mixer=mixer, seed=0, **kwargs)


def flat_params(learner: MixerLearner) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in learner.loss_module.parameters()])


def test_the_package_exports_the_mixer_learner_and_its_windows():
    """``fleet.algorithms`` names them (loaded on first use, each the module's own object)."""
    import fleet.algorithms as package
    from fleet.algorithms import mixing

    assert sorted(package.__all__) == sorted(package._WHERE)
    for name in package.__all__:
        assert getattr(package, name) is not None, name
    assert package.MixerLearner is mixing.MixerLearner is MixerLearner
    assert package.TeamNStepAccumulator is TeamNStepAccumulator
    assert package.TeamTransitions is TeamTransitions
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        package.Nope  # noqa: B018


# --------------------------------------------------------------------------- mixing
def test_vdn_q_tot_is_the_sum_of_the_live_uavs_chosen_q():
    agent = make("vdn", n=4)
    team = random_team(50, 4)
    t = team.agents
    q = agent.qnet.q_values(t.obs).gather(-1, t.action[..., None])[..., 0]
    expected = (q * t.mask).sum(-1)
    assert (~t.mask).any() and (q[~t.mask].abs() > 0).all()  # dead UAVs do have Q-values
    torch.testing.assert_close(agent.team_q(t.obs, t.action, t.mask), expected)


def test_qmix_weights_are_non_negative_and_q_tot_is_monotonic():
    agent = make("qmix", n=3)
    qmixer = agent.mixer.mixer
    state = torch.randn(200, S) * 3
    with torch.no_grad():  # mostly negative raw hyper-net outputs: QMixer's |.| must act
        for layer in (qmixer.hyper_w_1, qmixer.hyper_w_final):
            layer.bias.sub_(1.0)
    for layer in (qmixer.hyper_w_1, qmixer.hyper_w_final):
        assert (layer(state) < 0).float().mean() > 0.6
    # dQ_tot/dQ_i = Σ_e |W_1|_ie elu'(h_e) |w_2|_e: >= 0 everywhere iff the weights used are
    q = torch.randn(200, 3, 1, requires_grad=True)
    mask = torch.ones(200, 3, dtype=torch.bool)
    q_tot = agent.mixer(q, mask, state)
    (grad,) = torch.autograd.grad(q_tot.sum(), q)
    assert (grad >= 0).all() and (grad > 0).any()  # dQ_tot/dQ_i >= 0 for every agent
    with torch.no_grad():
        for i in range(3):
            higher = q.clone()
            higher[:, i] += torch.rand(200, 1) * 5
            assert (agent.mixer(higher, mask, state) >= q_tot - 1e-6).all()


@pytest.mark.parametrize("mixer", MIXERS)
def test_a_dead_uav_changes_neither_q_tot_nor_the_loss(mixer):
    """Its Q-values (through its observation), its action and its next observation can be
    anything, NaN included: Q_tot and the TD loss are exactly the same."""
    agent = make(mixer, cfg=dataclasses.replace(SMALL, double_dqn=True))
    team = random_team(64, 3, seed=1)
    t = team.agents
    dead = ~t.mask
    done = t.terminated  # flew at the window's start, not after it: not bootstrapped
    other = dataclasses.replace(
        t,
        obs=torch.where(dead[..., None], t.obs * 7 + 3, t.obs),
        action=torch.where(dead, (t.action + 1) % A, t.action),
        next_obs=torch.where((dead | done)[..., None], torch.nan, t.next_obs),
    )
    assert dead.any() and done.any()
    q_dead = agent.qnet.q_values(other.obs)[dead]
    assert not torch.allclose(q_dead, agent.qnet.q_values(t.obs)[dead])  # it did change
    args = (team.state,) if mixer == "qmix" else ()
    assert torch.equal(
        agent.team_q(t.obs, t.action, t.mask, *args),
        agent.team_q(other.obs, other.action, t.mask, *args),
    )
    losses = [
        agent.loss(agent.to_tensordict(TeamTransitions(x, team.state, team.next_state)))
        for x in (t, other)
    ]
    assert torch.isfinite(losses[0]) and torch.equal(losses[0], losses[1])


def test_qmix_dead_uav_is_a_zero_input_not_a_zero_q_that_drags_the_sum():
    """QMIX: whatever a dead UAV's Q (-50, 0, 50), Q_tot is bit-identical: its input is 0,
    which drops its column of W_1 from the mix. What stays is the hyper-net's bias path
    b_1(s), V(s), which belongs to no agent."""
    agent = make("qmix", n=2)
    state = torch.randn(10, S)
    q = torch.randn(10, 2, 1)
    one_dead = torch.tensor([[True, False]]).expand(10, 2)
    for value in (-50.0, 0.0, 50.0):
        varied = q.clone()
        varied[:, 1] = value
        torch.testing.assert_close(
            agent.mixer(varied, one_dead, state), agent.mixer(q, one_dead, state), rtol=0, atol=0
        )


# ---------------------------------------------------------------- team transitions
def test_team_entries_sum_rewards_and_end_the_team_only_when_every_flight_ended():
    agent = make("qmix", n=2, cfg=dataclasses.replace(SMALL, reward_scale=2.0))
    b = torch.tensor
    agents = Transitions(
        obs=torch.randn(5, 2, D),
        action=b([[0, 1]] * 5),
        reward=b([[1.0, 2.0], [1.0, 0.5], [3.0, 0.0], [1.0, 1.0], [0.0, 0.0]]),
        next_obs=torch.randn(5, 2, D),
        discount=torch.zeros(5, 2),
        steps=b([[3, 3], [1, 3], [2, 0], [2, 2], [0, 0]]),
        # 0: both fly on; 1: UAV 0 crashed, UAV 1 flies on; 2: UAV 1 was dead, UAV 0 ended
        # (team over); 3: step limit (truncated, bootstrapped); 4: nobody alive (dropped)
        terminated=b(
            [[False, False], [True, False], [True, False], [False, False], [False, False]]
        ),
        truncated=b([[False, False], [False, False], [False, False], [True, True], [False, False]]),
        mask=b([[True, True], [True, True], [True, False], [True, True], [False, False]]),
    )
    td = agent.to_tensordict(TeamTransitions(agents, torch.randn(5, S), torch.randn(5, S)))
    assert td.batch_size == (4,)
    assert td["next", "reward"][:, 0].tolist() == [6.0, 3.0, 6.0, 4.0]
    assert td["steps_to_next_obs"][:, 0].tolist() == [3, 3, 2, 2]
    assert td["next", "terminated"][:, 0].tolist() == [False, False, True, False]
    assert td["next", "done"][:, 0].tolist() == [False, False, True, True]
    assert td["next", "agents", "mask"].tolist() == [
        [True, True],
        [False, True],
        [False, False],
        [True, True],
    ]
    assert (td["agents", "observation"][2, 1] == 0).all()


def test_team_accumulator_carries_the_state_of_both_ends_of_each_window():
    """n = 3, one env copy, 2 UAVs: UAV 0 crashes at step 1, UAV 1 reaches at step 2."""
    acc = TeamNStepAccumulator(1, 2, D, S, n_step=3, gamma=0.5)
    states = [torch.full((1, S), float(t)) for t in range(4)]
    obs = [torch.full((1, 2, D), 10.0 + t) for t in range(4)]
    flags = [
        ([False, False], [True, True]),
        ([True, False], [True, True]),
        ([False, True], [False, True]),
    ]
    out = []
    for t, (term, mask) in enumerate(flags):
        out.append(
            acc.step(
                obs[t],
                torch.zeros(1, 2, dtype=torch.int64),
                torch.ones(1, 2),
                obs[t + 1],
                torch.tensor([term]),
                torch.zeros(1, 2, dtype=bool),
                torch.tensor([mask]),
                states[t],
                states[t + 1],
            )
        )
    assert [len(o) for o in out] == [0, 0, 3] and acc.pending == 0
    last = out[-1]
    assert last.state[:, 0].tolist() == [0.0, 1.0, 2.0]  # each window's first state
    assert last.next_state[:, 0].tolist() == [3.0, 3.0, 3.0]  # the state after the last step
    assert last.agents.obs.shape == (3, 2, D) and last.agents.obs[0, 0, 0] == 10.0
    assert last.agents.steps[0].tolist() == [2, 3]  # UAV 0 stopped at its crash
    with pytest.raises(ValueError, match=r"state must have shape \(1, 7\)"):
        acc.step(
            obs[0],
            torch.zeros(1, 2, dtype=torch.int64),
            torch.ones(1, 2),
            obs[1],
            torch.zeros(1, 2, dtype=bool),
            torch.zeros(1, 2, dtype=bool),
            torch.ones(1, 2, dtype=bool),
            torch.zeros(1, S + 1),
            states[1],
        )


@pytest.mark.skipif(not hasattr(NStepAccumulator, "state_dict"), reason="no n-step state yet")
def test_team_accumulator_state_round_trip():
    acc, clone = (TeamNStepAccumulator(2, 2, D, S, n_step=3, gamma=0.9) for _ in range(2))
    args = (
        torch.randn(2, 2, D),
        torch.zeros(2, 2, dtype=torch.int64),
        torch.ones(2, 2),
        torch.randn(2, 2, D),
        torch.zeros(2, 2, dtype=bool),
        torch.zeros(2, 2, dtype=bool),
        torch.ones(2, 2, dtype=bool),
        torch.randn(2, S),
        torch.randn(2, S),
    )
    acc.step(*args)
    clone.load_state_dict(acc.state_dict())
    a, b = acc.flush(), clone.flush()
    assert torch.equal(a.state, b.state) and torch.equal(a.next_state, b.next_state)


# ---------------------------------------------------------------------------- loss
def _qmix_by_hand(qmixer: torch.nn.Module, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
    """QMIX's mix written out: ``q (K, N)``, ``state (K, S)`` -> ``(K,)``."""
    k, n = q.shape
    w1 = qmixer.hyper_w_1(state).abs().view(k, n, -1)
    hidden = F.elu(torch.einsum("kn,kne->ke", q, w1) + qmixer.hyper_b_1(state))
    w2 = qmixer.hyper_w_final(state).abs()
    return (hidden * w2).sum(-1) + qmixer.V(state)[:, 0]


def _team_value(
    agent: MixerLearner,
    q: torch.Tensor,
    mask: torch.Tensor,
    state: torch.Tensor,
    mixer: torch.nn.Module,
) -> torch.Tensor:
    q = torch.where(mask, q, 0.0)
    return q.sum(-1) if agent.mixer_kind == "vdn" else _qmix_by_hand(mixer.mixer, q, state)


@pytest.mark.parametrize("mixer", MIXERS)
@pytest.mark.parametrize("double_dqn", [False, True])
def test_loss_on_a_hand_made_batch_equals_a_direct_computation(mixer, double_dqn):
    """y = Σ_i R_i * scale + γ^k (1 - team terminated) mix_target(Q'_i(o'_i, a*_i) over the
    UAVs still flying), a* = argmax of the online (double) or target net; loss = mean of
    squared errors (l2) against the online mix of the taken actions."""
    cfg = dataclasses.replace(
        SMALL, gamma=0.8, loss="l2", reward_scale=0.5, tau=0.5, double_dqn=double_dqn, hidden=(16,)
    )
    agent = make(mixer, cfg=cfg)
    agent.add(random_team(64, 3, seed=3))
    for _ in range(3):
        agent.update()
    with torch.no_grad():  # target nets far from the online ones: other greedy actions
        for value in agent.loss_module.target_local_value_network_params.values(True, True):
            value.add_(torch.randn_like(value) * 0.5)
    team = random_team(40, 3, seed=4)
    t, st, nst = team.agents, team.state, team.next_state
    live = t.mask.any(-1)
    t = Transitions(**{f.name: getattr(t, f.name)[live] for f in dataclasses.fields(t)})
    st, nst = st[live], nst[live]
    with torch.no_grad():
        q = agent.qnet(t.obs).gather(-1, t.action[..., None])[..., 0]
        q_tot = _team_value(agent, q, t.mask, st, agent.mixer)
        flying = t.mask & ~t.terminated
        chooser = agent.qnet(t.next_obs) if double_dqn else agent.target_q_values(t.next_obs)
        best = chooser.argmax(-1, keepdim=True)
        q_next = agent.target_q_values(t.next_obs).gather(-1, best)[..., 0]
        target_mixer = copy.deepcopy(agent.mixer)
        target_mixer.load_state_dict(
            {k.removeprefix("module."): v for k, v in agent.state_dict()["target_mixer"].items()}
        )
        v_next = _team_value(agent, q_next, flying, nst, target_mixer)
        over = (t.terminated | ~t.mask).all(-1)
        y = t.reward.sum(-1) * 0.5 + 0.8 ** t.steps.max(-1).values * (~over) * v_next
        direct = (q_tot - y).pow(2).mean()
    assert over.any() and not over.all() and (flying != t.mask).any()
    online_best = agent.qnet(t.next_obs).argmax(-1)
    assert (online_best != agent.target_q_values(t.next_obs).argmax(-1))[flying].any()
    loss = agent.loss(agent.to_tensordict(TeamTransitions(t, st, nst)))
    assert loss.item() == pytest.approx(direct.item(), rel=1e-5)


@pytest.mark.parametrize("mixer", MIXERS)
def test_bootstrap_action_respects_the_action_mask(mixer):
    mask = ActionMask(1, 3, (0, 1))  # obs columns 1, 2 mark actions 0, 1 blocked
    cfg = dataclasses.replace(SMALL, mask_blocked=True, eps_start=1.0, eps_end=1.0)
    agent = make(mixer, n=2, cfg=cfg, action_mask=mask)
    obs = torch.randn(100, 2, D)
    obs[..., 1:3] = 1.0
    assert (agent.qnet(obs)[..., :2] == MASKED_Q).all()
    assert not torch.isin(agent.act(obs), torch.tensor([0, 1])).any()
    agent.add(random_team(64, 2))
    assert math.isfinite(agent.update()["loss"])


# ------------------------------------------------------------------ checkpoints etc.
def _run(agent: MixerLearner, steps: int, seed: int = 9) -> list[dict[str, float]]:
    out = []
    for i in range(steps):
        agent.add(random_team(8, agent.n_agents, seed=seed + i))
        agent.record_env_steps(8)
        agent.act(torch.randn(4, agent.n_agents, D))
        out.append(agent.update())
    return out


@pytest.mark.parametrize("mixer", MIXERS)
@pytest.mark.parametrize("target_update", ["soft", "hard"])
def test_state_dict_round_trip_continues_identically(mixer, target_update):
    cfg = dataclasses.replace(SMALL, target_update=target_update, target_every=2)
    agent = make(mixer, cfg=cfg)
    agent.add(random_team(100, 3))
    _run(agent, steps=3)
    blob = io.BytesIO()
    torch.save(agent.state_dict(include_buffer=True), blob)
    blob.seek(0)
    clone = make(mixer, cfg=cfg)
    clone.load_state_dict(torch.load(blob, weights_only=True))
    assert len(clone) == len(agent) and clone.grad_steps == agent.grad_steps == 3
    assert _run(clone, steps=4) == _run(agent, steps=4)
    assert torch.equal(flat_params(clone), flat_params(agent))
    obs = torch.randn(3, 3, D)
    assert torch.equal(clone.target_q_values(obs), agent.target_q_values(obs))


@pytest.mark.parametrize("mixer", MIXERS)
def test_to_another_device_rebuilds_and_continues_identically(mixer):
    # "cpu:0" is another torch.device than "cpu": it takes the same path as a move to CUDA.
    still, moved = make(mixer), make(mixer)
    for agent in (still, moved):
        agent.add(random_team(100, 3))
        _run(agent, steps=2)
    assert moved.to("cpu:0") is moved and moved.device == torch.device("cpu:0")
    assert len(moved) == len(still)
    assert _run(moved, steps=3) == _run(still, steps=3)


def test_hard_update_copies_the_agent_net_and_the_mixer_every_target_every_steps():
    cfg = dataclasses.replace(SMALL, target_update="hard", target_every=2)
    agent = make("qmix", cfg=cfg)
    agent.add(random_team(100, 3))
    team = random_team(10, 3, seed=5)
    args = (team.agents.obs, team.agents.action, team.agents.mask, team.state)
    for step, same in ((1, False), (2, True)):
        agent.update()
        assert agent.grad_steps == step
        assert torch.equal(agent.team_q(*args), agent.team_q(*args, target=True)) == same


def test_load_state_dict_refuses_another_mixer_or_network():
    vdn = make("vdn")
    with pytest.raises(ValueError, match=r"mixer='vdn' \(this learner: 'qmix'\)"):
        make("qmix").load_state_dict(vdn.state_dict())
    with pytest.raises(ValueError, match=r"hidden"):
        make("vdn", cfg=dataclasses.replace(SMALL, hidden=(8,))).load_state_dict(vdn.state_dict())
    with pytest.raises(ValueError, match=r"fleet\.mixer"):
        vdn.load_state_dict({"format": "fleet.dqn/1"})


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mixing_embed_dim": 0}, "mixing_embed_dim must be a positive integer, got 0"),
        ({"mixing_embed_dim": 2.5}, "mixing_embed_dim must be a positive integer"),
        ({"mixer": "qtran"}, "mixer must be one of"),
        ({"shared": "yes"}, "shared must be true or false"),
    ],
)
def test_bad_mixer_settings_are_one_line_errors_naming_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message) as info:
        MixerLearner(D, A, 2, S, SMALL, **{"mixer": "qmix", **kwargs})
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="state_dim must be a positive integer"):
        MixerLearner(D, A, 2, 0, SMALL, mixer="qmix")


def test_independent_agent_networks_and_metrics():
    agent = make("qmix", shared=False)
    assert agent.qnet.shared is False
    agent.add(random_team(64, 3))
    metrics = agent.update()
    assert set(metrics) == {"loss", "q_mean", "q_tot", "td_error", "grad_norm"}
    assert all(isinstance(v, float) and math.isfinite(v) for v in metrics.values())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("mixer", MIXERS)
def test_cuda_learner_matches_its_cpu_round_trip(mixer):
    agent = make(mixer, device="cuda")
    agent.add(random_team(200, 3))
    _run(agent, steps=3)
    assert agent.act(torch.randn(2, 3, D, device="cuda")).device.type == "cuda"
    state = agent.state_dict(include_buffer=True)
    cpu = make(mixer)
    with pytest.warns(UserWarning, match="sampler RNG"):
        cpu.load_state_dict({k: v for k, v in state.items()})
    obs = torch.randn(4, 3, D)
    torch.testing.assert_close(cpu.qnet.q_values(obs), agent.qnet.q_values(obs.cuda()).cpu())
    agent.to("cpu")
    assert agent.device.type == "cpu" and len(agent) == len(cpu)
    assert math.isfinite(agent.update()["loss"])


# ------------------------------------------------------------------------ the env
@pytest.mark.parametrize("mixer", MIXERS)
def test_learner_runs_on_the_inspection_env_and_its_global_state(mixer):
    """Two UAVs, a 5-step limit: the mixer reads ``state()``; the time limit is a truncation
    (bootstrapped), so no stored window is terminal."""
    from conftest import make_scenario

    from fleet.envs import InspectionEnv

    env = InspectionEnv(
        make_scenario(
            uavs={"count": 2, "positions": [[5.5, 5.5, 5.5], [9.5, 5.5, 5.5]]},
            targets={
                "mode": "shared",
                "count": 2,
                "points": [[35.5, 35.5, 5.5], [30.5, 35.5, 5.5]],
            },
            episode={"max_steps": 5},
        )
    )
    agents = env.possible_agents
    dim, state_dim = env.observation_space(agents[0]).shape[0], env.state_space.shape[0]
    agent = MixerLearner(
        int(dim),
        int(env.action_space(agents[0]).n),
        2,
        int(state_dim),
        dataclasses.replace(SMALL, n_step=2),
        mixer=mixer,
        seed=0,
    )
    acc = agent.make_accumulator(1)
    obs_dict, _ = env.reset(seed=0)
    obs = np.stack([obs_dict[a] for a in agents])[None]
    for _ in range(5):
        state = env.state()[None]
        action = agent.act(torch.from_numpy(obs)).numpy()
        out = env.step({a: int(action[0, i]) for i, a in enumerate(agents)})
        next_obs = np.stack([out[0][a] for a in agents])[None]
        flags = [np.array([[d[a] for a in agents]]) for d in out[2:4]]
        agent.add(
            acc.step(
                obs,
                action,
                np.array([[out[1][a] for a in agents]]),
                next_obs,
                *flags,
                np.ones((1, 2), bool),
                state,
                env.state()[None],
            )
        )
        obs = next_obs
    assert not env.agents and len(agent) == 5
    stored = agent.buffer.storage.get(torch.arange(5))
    assert stored["next", "done"][:, 0].tolist() == [False] * 3 + [True] * 2  # n = 2
    assert not stored["next", "terminated"].any()
    assert ("state" in stored) == agent.needs_state == (mixer == "qmix")
    if agent.needs_state:
        assert torch.equal(stored["next", "state"][-1], torch.from_numpy(env.state()))
    assert math.isfinite(agent.update()["loss"])


# ------------------------------------------------------------------- cooperative game
class CoordinationGame:
    """E copies of a two-step, two-UAV game: at step t both UAVs must pick ``GOOD[t]``
    together; any other joint action ends the episode (terminated, reward 0). Both right at
    the last step: reward 1, all of it paid to UAV 0, UAV 1 gets 0, so UAV 1 can only learn
    from the team reward. Observation and state: the one-hot step."""

    GOOD = ((2, 0), (1, 2))  # (UAV 0, UAV 1) per step

    def __init__(self, n_envs: int) -> None:
        self.n_envs = n_envs
        self.t = np.zeros(n_envs, dtype=int)

    def obs(self) -> np.ndarray:
        one_hot = np.eye(2, dtype=np.float32)[self.t]  # (E, 2)
        return np.repeat(one_hot[:, None, :], 2, axis=1)

    def state(self) -> np.ndarray:
        return np.eye(2, dtype=np.float32)[self.t]

    def step(self, action: np.ndarray) -> tuple[np.ndarray, ...]:
        good = np.asarray(self.GOOD)[self.t]  # (E, 2)
        right = (action == good).all(axis=1)
        last = self.t == 1
        reward = np.zeros((self.n_envs, 2), dtype=np.float32)
        reward[:, 0] = right & last
        ended = ~right | last
        terminated = np.repeat(ended[:, None], 2, axis=1)
        self.t = np.where(ended, 0, self.t + 1)
        return reward, terminated


#: settings of the game's learners: 200 rounds of 16 env steps, ε from 1 to 0.05 in 2,000
GAME = DQNConfig(
    hidden=(32,),
    batch_size=64,
    buffer_size=4_000,
    learning_starts=64,
    lr=5e-3,
    gamma=0.9,
    eps_start=1.0,
    eps_end=0.05,
    eps_anneal_steps=2_000,
    tau=0.05,
    train_every=16,
    agent_id=True,
)


def play(agent, game: CoordinationGame, rounds: int = 200) -> list[list[int]]:
    """Train ``agent`` (a mixer, or a ``DQNLearner`` on the UAVs' own rewards) on ``game``;
    return its greedy joint action at each step."""
    acc = agent.make_accumulator(game.n_envs)
    alive = np.ones((game.n_envs, 2), dtype=bool)
    team = isinstance(agent, MixerLearner)
    for _ in range(rounds):
        obs, state = game.obs(), game.state()
        action = agent.act(torch.from_numpy(obs)).numpy()
        reward, terminated = game.step(action)
        final_obs = np.where(terminated[..., None], obs, game.obs())  # before the reset
        final_state = np.where(terminated[:, :1], state, game.state())
        args = (obs, action, reward, final_obs, terminated, ~alive, alive)
        agent.add(acc.step(*args, state, final_state) if team else acc.step(*args))
        for _ in range(agent.record_env_steps(game.n_envs)):
            agent.update()
    return agent.act(torch.eye(2)[:, None, :].expand(2, 2, 2), explore=False).tolist()


@pytest.mark.slow
@pytest.mark.parametrize(("mixer", "n_step", "updates"), [("vdn", 1, 1), ("qmix", 2, 2)])
def test_learns_a_cooperative_game_that_needs_both_uavs(mixer, n_step, updates):
    """Seeds 1-24 all learn it (measured); the test plays seed 1."""
    cfg = dataclasses.replace(GAME, n_step=n_step, updates_per_step=updates)
    agent = MixerLearner(2, 3, 2, 2, cfg, mixer=mixer, mixing_embed_dim=8, seed=1)
    assert play(agent, CoordinationGame(16)) == [list(g) for g in CoordinationGame.GOOD]


@pytest.mark.slow
def test_the_game_is_not_learned_from_the_uavs_own_rewards():
    """The same budget for a shared DQN on each UAV's own reward: UAV 1 is never paid, so it
    does not learn its part (seeds 0-7 all fail, measured)."""
    agent = DQNLearner(2, 3, 2, dataclasses.replace(GAME, updates_per_step=2), seed=1)
    greedy = play(agent, CoordinationGame(16))
    assert greedy != [list(g) for g in CoordinationGame.GOOD]
