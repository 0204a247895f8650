"""Tests of fleet.algorithms: config, Q-networks, n-step returns, the DQN learner."""

from __future__ import annotations

import dataclasses
import io
import math

import pytest
import torch

from fleet.algorithms import (
    ActionMask,
    DQNConfig,
    DQNLearner,
    NStepAccumulator,
    Transitions,
    make_qnet,
)
from fleet.algorithms.qnet import MASKED_Q

pytestmark = pytest.mark.usefixtures("one_torch_thread")

D, A = 5, 27  # observation length, actions

# Small, fast settings for learner tests; fields a test cares about are set there.
SMALL = DQNConfig(hidden=(32, 32), batch_size=32, buffer_size=2_000, learning_starts=0)


def random_transitions(k: int, n: int, seed: int = 0, obs_dim: int = D) -> Transitions:
    """K joint one-step transitions of N agents with random content."""
    g = torch.Generator().manual_seed(seed)
    terminated = torch.rand(k, n, generator=g) < 0.2
    return Transitions(
        obs=torch.randn(k, n, obs_dim, generator=g),
        action=torch.randint(0, A, (k, n), generator=g),
        reward=torch.randn(k, n, generator=g),
        next_obs=torch.randn(k, n, obs_dim, generator=g),
        discount=torch.where(terminated, 0.0, 0.99),
        steps=torch.ones(k, n, dtype=torch.int64),
        terminated=terminated,
        truncated=torch.zeros(k, n, dtype=torch.bool),
        mask=torch.rand(k, n, generator=g) < 0.8,
    )


def one_transition(
    n: int, *, terminated: bool, steps: list[int], reward: list[float]
) -> Transitions:
    """A single joint transition (K=1) with every agent alive."""
    g = torch.Generator().manual_seed(7)
    return Transitions(
        obs=torch.randn(1, n, D, generator=g),
        action=torch.tensor([[3, 11][:n]]),
        reward=torch.tensor([reward]),
        next_obs=torch.randn(1, n, D, generator=g),
        discount=torch.zeros(1, n),  # not read by the learner: it uses steps + terminated
        steps=torch.tensor([steps]),
        terminated=torch.full((1, n), terminated),
        truncated=torch.zeros(1, n, dtype=torch.bool),
        mask=torch.ones(1, n, dtype=torch.bool),
    )


def flat_params(learner: DQNLearner) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in learner.qnet.parameters()])


# ----------------------------------------------------------------------------- config


def test_config_defaults_are_valid_and_snapshot_is_plain():
    cfg = DQNConfig()
    assert cfg.hidden == (256, 256) and cfg.n_step == 1 and cfg.double_dqn
    snapshot = cfg.to_dict()
    assert snapshot["hidden"] == [256, 256]
    assert DQNConfig(**snapshot) == cfg  # a YAML/JSON list round-trips to the tuple


def test_config_is_the_definition_the_settings_check():
    """``DQNConfig`` holds each setting's default, help and bounds; the checks a user meets are
    made from them in ``fleet.settings`` (see tests/test_config.py), so this layer imports no
    pydantic and a direct construction takes the values as given."""
    for f in dataclasses.fields(DQNConfig):
        assert f.metadata["help"].strip(), f.name
    bounded = {f.name for f in dataclasses.fields(DQNConfig) if {"ge", "gt"} & set(f.metadata)}
    assert {"gamma", "lr", "batch_size", "buffer_size", "n_step", "hidden"} <= bounded
    assert DQNConfig(hidden=[8, 8]).hidden == (8, 8)  # YAML lists become hashable tuples


def test_the_mixer_learner_takes_its_width_and_sharing_from_the_config():
    from fleet.algorithms import MixerLearner

    cfg = dataclasses.replace(SMALL, hidden=(8,), mixing_embed_dim=4, mixer_shared=False)
    agent = MixerLearner(D, A, 2, 3, cfg, mixer="qmix")
    assert (agent.mixing_embed_dim, agent.shared, agent.qnet.shared) == (4, False, False)
    given = MixerLearner(D, A, 2, 3, cfg, mixer="qmix", mixing_embed_dim=6, shared=True)
    assert (given.mixing_embed_dim, given.shared) == (6, True)


def test_config_rejects_unknown_fields():
    with pytest.raises(TypeError):
        DQNConfig(n_steps=3)


# ---------------------------------------------------------------------------- Q-nets


@pytest.mark.parametrize("learner", ["shared", "independent"])
@pytest.mark.parametrize("n_agents", [1, 3])
def test_qnet_maps_batched_obs_to_q_values(learner, n_agents):
    cfg = DQNConfig(learner=learner, hidden=(16, 8))
    net = make_qnet(D, A, n_agents, cfg)
    obs = torch.randn(4, n_agents, D)
    q = net(obs)
    assert q.shape == (4, n_agents, A)
    torch.testing.assert_close(net.q_values(obs), q.detach())  # fast path, same function


@pytest.mark.parametrize("learner", ["shared", "independent"])
def test_dueling_head_is_value_plus_centred_advantages(learner):
    n = 2
    net = make_qnet(D, A, n, DQNConfig(learner=learner, hidden=(16,), dueling=True))
    obs = torch.randn(5, n, D)
    raw = net.mlp(net._with_agent_id(obs))  # the last layer: 1 value + A advantages
    assert raw.shape == (5, n, A + 1)
    value, adv = raw[..., :1], raw[..., 1:]
    q = net(obs)
    torch.testing.assert_close(q, value + adv - adv.mean(dim=-1, keepdim=True))
    torch.testing.assert_close(q.mean(dim=-1), value.squeeze(-1))  # advantages centre on V
    torch.testing.assert_close(net.q_values(obs), q.detach())  # fast path, same function


def test_independent_has_one_parameter_set_per_agent_shared_has_one():
    n = 3
    shared = make_qnet(D, A, n, DQNConfig(learner="shared", agent_id=False, hidden=(16,)))
    indep = make_qnet(D, A, n, DQNConfig(learner="independent", hidden=(16,)))
    n_shared = sum(p.numel() for p in shared.parameters())
    assert sum(p.numel() for p in indep.parameters()) == n * n_shared
    assert all(p.shape[0] == n for p in indep.parameters())

    # Same observation for every agent: shared gives identical rows, independent does not.
    obs = torch.randn(2, 1, D).expand(2, n, D)
    q_shared, q_indep = shared(obs), indep(obs)
    torch.testing.assert_close(q_shared[:, 0], q_shared[:, 2])
    assert not torch.allclose(q_indep[:, 0], q_indep[:, 2])

    # Agent 1's output depends on agent 1's parameter slice only.
    indep(torch.randn(2, n, D))[:, 1].sum().backward()
    for p in indep.parameters():
        assert p.grad[1].abs().sum() > 0
        assert p.grad[0].abs().sum() == 0 and p.grad[2].abs().sum() == 0


def test_shared_net_appends_one_hot_agent_id():
    n = 3
    net = make_qnet(D, A, n, DQNConfig(learner="shared", agent_id=True, hidden=(16,)))
    obs = torch.randn(2, n, D)
    x = net._with_agent_id(obs)
    assert x.shape == (2, n, D + n)
    torch.testing.assert_close(x[..., :D], obs)
    torch.testing.assert_close(x[..., D:], torch.eye(n).expand(2, n, n))
    first_layer = next(iter(net.parameters()))
    assert first_layer.shape[-1] == D + n
    # Same observation for every agent: the id makes the rows differ.
    q = net(torch.randn(2, 1, D).expand(2, n, D))
    assert not torch.allclose(q[:, 0], q[:, 1])


def test_single_agent_networks_are_the_same_for_both_learners():
    shapes = {}
    for learner in ("shared", "independent"):
        net = make_qnet(D, A, 1, DQNConfig(learner=learner, agent_id=True, hidden=(16,)))
        shapes[learner] = [p.numel() for p in net.parameters()]
        assert net(torch.randn(4, 1, D)).shape == (4, 1, A)
    assert shapes["shared"] == shapes["independent"]


# ----------------------------------------------------------------------------- n-step


def _bools(rows):
    return torch.tensor(rows, dtype=torch.bool)


def test_nstep_one_is_exactly_the_one_step_transition():
    e, n, steps = 2, 3, 6
    acc = NStepAccumulator(e, n, D, n_step=1, gamma=0.9)
    g = torch.Generator().manual_seed(0)
    for _ in range(steps):
        obs, next_obs = torch.randn(e, n, D, generator=g), torch.randn(e, n, D, generator=g)
        action = torch.randint(0, A, (e, n), generator=g)
        reward = torch.randn(e, n, generator=g)
        terminated = torch.rand(e, n, generator=g) < 0.3
        truncated = ~terminated & (torch.rand(e, n, generator=g) < 0.3)
        mask = torch.rand(e, n, generator=g) < 0.8
        out = acc.step(obs, action, reward, next_obs, terminated, truncated, mask)
        assert len(out) == e and acc.pending == 0
        torch.testing.assert_close(out.obs, obs)
        torch.testing.assert_close(out.action, action)
        torch.testing.assert_close(out.reward, torch.where(mask, reward, 0.0))
        torch.testing.assert_close(out.next_obs, torch.where(mask[..., None], next_obs, 0.0))
        assert torch.equal(out.terminated, terminated & mask)
        assert torch.equal(out.truncated, truncated & mask)
        assert torch.equal(out.mask, mask)
        assert torch.equal(out.steps, mask.long())
        expected = torch.where(mask & ~terminated, 0.9, 0.0)
        torch.testing.assert_close(out.discount, expected)


def test_nstep_terminated_truncated_and_finished_agents_by_hand():
    """E=1, N=2, n=3, γ=0.5. Agent 0 terminates at t=3; agent 1 is truncated at t=1."""
    gamma = 0.5
    acc = NStepAccumulator(1, 2, 1, n_step=3, gamma=gamma)
    obs = [torch.tensor([[[10.0 * t], [20.0 * t]]]) for t in range(5)]  # (1, 2, 1)
    nobs = [o + 1.0 for o in obs]
    rewards = [[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]]
    terminated = [[False, False], [False, False], [False, False], [True, False]]
    truncated = [[False, False], [False, True], [False, False], [False, False]]
    mask = [[True, True], [True, True], [True, False], [True, False]]
    outs = []
    for t in range(4):
        outs.append(
            acc.step(
                obs[t],
                torch.tensor([[t, t]]),
                torch.tensor([rewards[t]]),
                nobs[t],
                _bools([terminated[t]]),
                _bools([truncated[t]]),
                _bools([mask[t]]),
            )
        )
    assert [len(o) for o in outs] == [0, 0, 1, 3]  # window 0 at age 3; 1, 2, 3 at episode end
    assert acc.pending == 0

    w0 = outs[2]  # start t=0
    torch.testing.assert_close(w0.reward, torch.tensor([[1 + 0.5 * 2 + 0.25 * 3, 10 + 0.5 * 20]]))
    assert w0.steps.tolist() == [[3, 2]]
    torch.testing.assert_close(w0.discount, torch.tensor([[0.125, 0.25]]))  # bootstrap both
    assert w0.terminated.tolist() == [[False, False]]
    assert w0.truncated.tolist() == [[False, True]]
    torch.testing.assert_close(
        w0.next_obs[0, :, 0], torch.tensor([nobs[2][0, 0, 0], nobs[1][0, 1, 0]])
    )
    torch.testing.assert_close(w0.obs, obs[0])

    w = outs[3]  # starts t=1, 2, 3 in that order
    assert w.action[:, 0].tolist() == [1, 2, 3]
    torch.testing.assert_close(w.reward[:, 0], torch.tensor([2 + 1.5 + 1.0, 3 + 2.0, 4.0]))
    assert w.steps[:, 0].tolist() == [3, 2, 1]
    assert w.terminated[:, 0].all() and not w.truncated[:, 0].any()
    torch.testing.assert_close(w.discount[:, 0], torch.zeros(3))  # never bootstrap past terminal
    # Agent 1: truncated at its only step of window 1; gone (masked) in windows 2 and 3.
    assert w.mask[:, 1].tolist() == [True, False, False]
    torch.testing.assert_close(w.reward[0, 1], torch.tensor(20.0))
    torch.testing.assert_close(w.discount[:, 1], torch.tensor([0.5, 0.0, 0.0]))
    torch.testing.assert_close(w.next_obs[0, 1], nobs[1][0, 1])
    assert w.truncated[:, 1].tolist() == [True, False, False]

    # The env was reset: a fresh window starts, nothing of the old episode leaks into it.
    alive = _bools([[True, True]])
    out = acc.step(
        obs[4], torch.tensor([[0, 0]]), torch.tensor([[5.0, 50.0]]), nobs[4], ~alive, ~alive, alive
    )
    assert len(out) == 0 and acc.pending == 1
    flushed = acc.flush()
    torch.testing.assert_close(flushed.reward, torch.tensor([[5.0, 50.0]]))
    torch.testing.assert_close(flushed.discount, torch.tensor([[0.5, 0.5]]))  # partial: bootstrap
    assert acc.pending == 0


def test_nstep_truncation_of_the_whole_env_bootstraps_from_the_final_obs():
    gamma = 0.9
    acc = NStepAccumulator(1, 1, 1, n_step=3, gamma=gamma)
    alive, no = _bools([[True]]), _bools([[False]])
    assert (
        len(
            acc.step(
                torch.zeros(1, 1, 1),
                torch.zeros(1, 1),
                torch.ones(1, 1),
                torch.ones(1, 1, 1),
                no,
                no,
                alive,
            )
        )
        == 0
    )
    out = acc.step(
        torch.ones(1, 1, 1),
        torch.zeros(1, 1),
        torch.full((1, 1), 2.0),
        torch.full((1, 1, 1), 7.0),
        no,
        alive,
        alive,
    )
    torch.testing.assert_close(out.reward[:, 0], torch.tensor([1 + gamma * 2, 2.0]))
    torch.testing.assert_close(out.discount[:, 0], torch.tensor([gamma**2, gamma]))
    torch.testing.assert_close(out.next_obs[:, 0, 0], torch.tensor([7.0, 7.0]))
    assert out.truncated.all() and not out.terminated.any()


def test_nstep_env_copies_are_independent():
    acc = NStepAccumulator(2, 1, 1, n_step=2, gamma=1.0)
    alive = _bools([[True], [True]])
    ends = _bools([[False], [True]])  # copy 1 terminates at once, copy 0 goes on
    out = acc.step(
        torch.zeros(2, 1, 1),
        torch.zeros(2, 1),
        torch.tensor([[1.0], [2.0]]),
        torch.zeros(2, 1, 1),
        ends,
        ~alive,
        alive,
    )
    assert len(out) == 1 and out.reward.item() == 2.0 and out.terminated.item()
    out = acc.step(
        torch.zeros(2, 1, 1),
        torch.zeros(2, 1),
        torch.tensor([[3.0], [5.0]]),
        torch.zeros(2, 1, 1),
        ~alive,
        ~alive,
        alive,
    )
    # Copy 0: its t=0 window is complete (1 + 3); copy 1's new window (t=1) is still open.
    assert len(out) == 1 and out.reward.item() == 4.0 and out.steps.item() == 2
    assert acc.pending == 2


def test_nstep_rejects_bad_shapes():
    acc = NStepAccumulator(2, 3, D, n_step=2, gamma=0.9)
    with pytest.raises(ValueError, match="obs must have shape"):
        acc.step(
            torch.zeros(2, 3, D + 1),
            *([torch.zeros(2, 3)] * 2),
            torch.zeros(2, 3, D),
            *([torch.zeros(2, 3)] * 3),
        )


# ------------------------------------------------------------------------------- DQN


@pytest.mark.parametrize("learner", ["shared", "independent"])
def test_masked_agents_contribute_nothing(learner):
    cfg = dataclasses.replace(SMALL, learner=learner)
    batch = random_transitions(64, 3)
    changed = dataclasses.replace(
        batch,
        reward=torch.where(batch.mask, batch.reward, 1e3),
        obs=torch.where(batch.mask[..., None], batch.obs, -50.0),
        next_obs=torch.where(batch.mask[..., None], batch.next_obs, torch.nan),
        terminated=torch.where(batch.mask, batch.terminated, ~batch.terminated),
    )
    a, b = DQNLearner(D, A, 3, cfg, seed=1), DQNLearner(D, A, 3, cfg, seed=1)
    a.add(batch)
    b.add(changed)
    for _ in range(3):
        assert a.update() == b.update()
    torch.testing.assert_close(flat_params(a), flat_params(b))


@pytest.mark.parametrize("learner", ["shared", "independent"])
def test_no_bootstrapping_past_terminated(learner):
    cfg = dataclasses.replace(SMALL, learner=learner, loss="l2")
    agent = DQNLearner(D, A, 2, cfg, seed=0)
    item = one_transition(2, terminated=True, steps=[1, 3], reward=[1.5, -2.0])
    agent.add(item)
    q_taken = agent.qnet.q_values(item.obs).gather(-1, item.action[..., None])[..., 0]
    metrics = agent.update()  # every sample is that one transition
    expected = (q_taken - item.reward).pow(2).mean()  # target == r
    assert metrics["loss"] == pytest.approx(expected.item(), rel=1e-5)
    assert metrics["q_mean"] == pytest.approx(q_taken.mean().item(), rel=1e-5)


@pytest.mark.parametrize("double_dqn", [True, False])
def test_nstep_target_uses_gamma_to_the_k_and_the_target_net(double_dqn):
    cfg = dataclasses.replace(SMALL, double_dqn=double_dqn, loss="l2", gamma=0.9)
    agent = DQNLearner(D, A, 2, cfg, seed=0)
    for value in agent.loss_module.target_value_network_params.values(True, True):
        value.data.add_(0.3 * torch.randn_like(value))  # target != online
    item = one_transition(2, terminated=False, steps=[2, 3], reward=[1.0, -1.0])
    agent.add(item)
    q_taken = agent.qnet.q_values(item.obs).gather(-1, item.action[..., None])[..., 0]
    q_target_next = agent.target_q_values(item.next_obs)
    if double_dqn:
        best = agent.qnet.q_values(item.next_obs).argmax(-1, keepdim=True)
        bootstrap = q_target_next.gather(-1, best)[..., 0]
    else:
        bootstrap = q_target_next.max(-1).values
    target = item.reward + torch.tensor([[0.9**2, 0.9**3]]) * bootstrap
    metrics = agent.update()
    assert metrics["loss"] == pytest.approx((q_taken - target).pow(2).mean().item(), rel=1e-5)
    assert metrics["td_error"] == pytest.approx((q_taken - target).abs().mean().item(), rel=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("learner", ["shared", "independent"])
def test_dqn_learns_a_contextual_bandit(learner):
    """Each UAV sees one of C contexts (one-hot); only action best[c] pays 1."""
    n_ctx, n_envs, n_agents = 6, 8, 2
    best = torch.tensor([3, 17, 0, 26, 9, 12])
    cfg = DQNConfig(
        learner=learner,
        hidden=(64,),
        lr=2e-3,
        batch_size=64,
        buffer_size=5_000,
        learning_starts=200,
        train_every=4,
        eps_anneal_steps=1_500,
        eps_end=0.1,
    )
    agent = DQNLearner(n_ctx, A, n_agents, cfg, seed=3)
    acc = agent.make_accumulator(n_envs)
    g = torch.Generator().manual_seed(0)
    done = torch.ones(n_envs, n_agents, dtype=torch.bool)  # one-step episodes
    for _ in range(300):
        ctx = torch.randint(0, n_ctx, (n_envs, n_agents), generator=g)
        obs = torch.nn.functional.one_hot(ctx, n_ctx).float()
        action = agent.act(obs)
        reward = (action == best[ctx]).float()
        agent.add(acc.step(obs, action, reward, obs, done, ~done, done))
        for _ in range(agent.record_env_steps(n_envs)):
            agent.update()
    assert agent.grad_steps >= 400
    ctx = torch.arange(n_ctx).repeat(n_agents, 1).T  # every context for every UAV
    greedy = agent.act(torch.nn.functional.one_hot(ctx, n_ctx).float(), explore=False)
    accuracy = (greedy == best[ctx]).float().mean().item()
    assert accuracy > 0.9


@pytest.mark.slow
@pytest.mark.parametrize("n_step", [1, 2])
def test_dqn_learns_a_delayed_reward(n_step):
    """Two-step episodes: at the start, action ``best`` leads to the good state; whatever is done
    there pays 1 (0 in the bad state) and ends the episode. The first choice is only learnable
    by bootstrapping (n_step=1) or through the 2-step return (n_step=2)."""
    n_envs, n_agents, gamma, best = 8, 2, 0.9, 13
    cfg = DQNConfig(
        hidden=(64,),
        lr=2e-3,
        gamma=gamma,
        n_step=n_step,
        tau=0.05,
        batch_size=64,
        buffer_size=5_000,
        learning_starts=200,
        train_every=4,
        eps_anneal_steps=2_000,
        eps_end=0.1,
    )
    agent = DQNLearner(3, A, n_agents, cfg, seed=0)  # states: start, good, bad
    acc = agent.make_accumulator(n_envs)
    alive = torch.ones(n_envs, n_agents, dtype=torch.bool)
    state = torch.zeros(n_envs, n_agents, dtype=torch.int64)
    for t in range(400):
        obs = torch.nn.functional.one_hot(state, 3).float()
        action = agent.act(obs)
        if t % 2 == 0:
            next_state, reward, ends = torch.where(action == best, 1, 2), 0.0 * obs[..., 0], ~alive
        else:
            next_state, reward, ends = state, (state == 1).float(), alive
        next_obs = torch.nn.functional.one_hot(next_state, 3).float()
        agent.add(acc.step(obs, action, reward, next_obs, ends, ~alive, alive))
        for _ in range(agent.record_env_steps(n_envs)):
            agent.update()
        state = next_state if t % 2 == 0 else torch.zeros_like(state)
    start = torch.nn.functional.one_hot(torch.zeros(1, n_agents, dtype=torch.int64), 3).float()
    assert (agent.act(start, explore=False) == best).all()
    q_best = agent.qnet.q_values(start)[..., best]
    torch.testing.assert_close(q_best, torch.full_like(q_best, gamma), atol=0.15, rtol=0)


def _run(agent: DQNLearner, steps: int = 5) -> list[torch.Tensor]:
    """Act and update a few times on fixed inputs; return the actions."""
    obs = torch.randn(4, agent.n_agents, D, generator=torch.Generator().manual_seed(5))
    actions = []
    for _ in range(steps):
        actions.append(agent.act(obs))
        agent.record_env_steps(4)
        agent.update()
    return actions


@pytest.mark.parametrize("learner", ["shared", "independent"])
def test_same_seed_same_actions_and_parameters(learner):
    cfg = dataclasses.replace(SMALL, learner=learner, eps_anneal_steps=100)
    runs = []
    for seed in (4, 4, 5):
        agent = DQNLearner(D, A, 3, cfg, seed=seed)
        agent.add(random_transitions(100, 3))
        runs.append((_run(agent), flat_params(agent)))
    (acts_a, params_a), (acts_b, params_b), (acts_c, params_c) = runs
    assert all(torch.equal(x, y) for x, y in zip(acts_a, acts_b, strict=True))
    assert torch.equal(params_a, params_b)
    assert not torch.equal(params_a, params_c)
    assert not all(torch.equal(x, y) for x, y in zip(acts_a, acts_c, strict=True))


def test_global_rng_is_left_alone():
    before = torch.get_rng_state()
    agent = DQNLearner(D, A, 2, SMALL, seed=0)
    agent.add(random_transitions(50, 2))
    _run(agent, steps=2)
    assert torch.equal(torch.get_rng_state(), before)


@pytest.mark.parametrize("include_buffer", [True, False])
@pytest.mark.parametrize("target_update", ["soft", "hard"])
def test_state_dict_round_trip_continues_exactly(include_buffer, target_update):
    cfg = dataclasses.replace(
        SMALL, eps_anneal_steps=50, target_update=target_update, target_every=3
    )
    agent = DQNLearner(D, A, 3, cfg, seed=0)
    agent.add(random_transitions(200, 3))
    _run(agent, steps=4)

    blob = io.BytesIO()
    torch.save(agent.state_dict(include_buffer=include_buffer), blob)
    blob.seek(0)
    state = torch.load(blob, weights_only=True)

    clone = DQNLearner(D, A, 3, cfg, seed=99)  # a different seed: everything must come from state
    if not include_buffer:
        clone.add(random_transitions(200, 3))
    clone.load_state_dict(state)
    assert (clone.env_steps, clone.grad_steps, clone.epsilon) == (
        agent.env_steps,
        agent.grad_steps,
        agent.epsilon,
    )
    torch.testing.assert_close(flat_params(clone), flat_params(agent), rtol=0, atol=0)
    obs = torch.randn(4, 3, D)
    for _ in range(4):
        assert torch.equal(clone.act(obs), agent.act(obs))
        assert clone.update() == agent.update()
    torch.testing.assert_close(flat_params(clone), flat_params(agent), rtol=0, atol=0)
    torch.testing.assert_close(clone.target_q_values(obs), agent.target_q_values(obs))


def test_to_another_device_rebuilds_and_continues_exactly():
    # "cpu:0" is another torch.device than "cpu": it takes the same path as a move to CUDA.
    runs = []
    for move in (False, True):
        agent = DQNLearner(D, A, 2, SMALL, seed=0)
        agent.add(random_transitions(100, 2))
        _run(agent, steps=3)
        if move:
            assert agent.to("cpu:0") is agent and agent.device == torch.device("cpu:0")
        runs.append(agent)
    still, moved = runs
    assert len(moved) == 100
    obs = torch.randn(3, 2, D)
    for _ in range(3):
        assert torch.equal(still.act(obs), moved.act(obs))
        assert still.update() == moved.update()


def test_load_state_dict_refuses_a_different_network():
    agent = DQNLearner(D, A, 2, SMALL, seed=0)
    other = DQNLearner(D, A, 3, dataclasses.replace(SMALL, learner="independent"), seed=0)
    with pytest.raises(ValueError, match=r"n_agents=2.*learner='shared'"):
        other.load_state_dict(agent.state_dict())


def test_update_schedule_and_epsilon():
    cfg = dataclasses.replace(
        SMALL,
        learning_starts=10,
        train_every=4,
        updates_per_step=2,
        eps_start=1.0,
        eps_end=0.2,
        eps_anneal_steps=100,
    )
    agent = DQNLearner(D, A, 2, cfg, seed=0)
    assert agent.epsilon == 1.0
    assert agent.record_env_steps(8) == 0  # buffer still empty
    agent.add(random_transitions(10, 2))
    assert agent.record_env_steps(1) == 0  # 9: no multiple of 4 crossed
    assert agent.record_env_steps(3) == 2  # 12
    assert agent.record_env_steps(8) == 4  # 20: crossed 16 and 20
    assert agent.epsilon == pytest.approx(1.0 - 0.8 * 20 / 100)
    agent.record_env_steps(1_000)
    assert agent.epsilon == pytest.approx(0.2)


def test_greedy_acting_uses_no_randomness_and_epsilon_one_is_uniform():
    agent = DQNLearner(D, A, 2, dataclasses.replace(SMALL, eps_end=1.0), seed=0)
    obs = torch.randn(500, 2, D)
    state = agent.exploration.generator.get_state()
    greedy = agent.act(obs, explore=False)
    assert torch.equal(agent.exploration.generator.get_state(), state)
    assert torch.equal(greedy, agent.qnet(obs).argmax(-1))
    random = agent.act(obs, explore=True)
    assert random.dtype == torch.int64 and random.shape == (500, 2)
    assert random.min() >= 0 and random.max() < A
    assert len(random.unique()) == A and (random != greedy).float().mean() > 0.9


def test_hard_target_update_copies_every_target_every_steps():
    cfg = dataclasses.replace(SMALL, target_update="hard", target_every=3)
    agent = DQNLearner(D, A, 2, cfg, seed=0)
    agent.add(random_transitions(100, 2))
    obs = torch.randn(8, 2, D)
    start = agent.target_q_values(obs)
    agent.update()
    agent.update()
    torch.testing.assert_close(agent.target_q_values(obs), start)
    agent.update()
    torch.testing.assert_close(agent.target_q_values(obs), agent.qnet.q_values(obs))


def test_act_and_update_reject_misuse():
    agent = DQNLearner(D, A, 2, SMALL, seed=0)
    with pytest.raises(ValueError, match=r"obs must have shape \(B, 2, 5\)"):
        agent.act(torch.zeros(4, 3, D))
    with pytest.raises(RuntimeError, match="replay buffer is empty"):
        agent.update()


def test_metrics_are_finite_floats():
    agent = DQNLearner(D, A, 2, dataclasses.replace(SMALL, grad_clip=None), seed=0)
    agent.add(random_transitions(100, 2))
    metrics = agent.update()
    assert set(metrics) == {"loss", "q_mean", "td_error", "grad_norm"}
    assert all(isinstance(v, float) and math.isfinite(v) for v in metrics.values())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("learner", ["shared", "independent"])
def test_cuda_learner_matches_its_cpu_round_trip(learner):
    cfg = dataclasses.replace(SMALL, learner=learner)
    agent = DQNLearner(D, A, 3, cfg, device="cuda", seed=0)
    agent.add(random_transitions(200, 3))
    actions = _run(agent, steps=3)
    assert all(a.device.type == "cpu" for a in actions)  # follow the obs' device
    assert agent.act(torch.randn(2, 3, D, device="cuda")).device.type == "cuda"
    blob = io.BytesIO()
    torch.save(agent.state_dict(include_buffer=True), blob)
    blob.seek(0)
    state = torch.load(blob, weights_only=True, map_location="cpu")
    cpu = DQNLearner(D, A, 3, cfg, device="cpu", seed=0)
    with pytest.warns(UserWarning, match="sampler RNG"):
        cpu.load_state_dict(state)
    obs = torch.randn(4, 3, D)
    torch.testing.assert_close(cpu.qnet.q_values(obs), agent.qnet.q_values(obs.cuda()).cpu())
    assert len(cpu) == len(agent)
    agent.to("cpu")
    assert agent.device.type == "cpu" and len(agent) == 200
    assert math.isfinite(agent.update()["loss"])


# ---------------------------------------------------------------------- action mask
#: observation columns 1..4 mark actions 0, 5, 20 and 26 blocked (column 0 is something else)
MASK = ActionMask(1, 5, (0, 5, 20, 26))


def _masked_obs(k: int, n: int, blocked: list[int]) -> torch.Tensor:
    obs = torch.randn(k, n, D, generator=torch.Generator().manual_seed(k))
    obs[..., 1:5] = 0.0
    for column in blocked:
        obs[..., 1 + column] = 1.0
    return obs


@pytest.mark.parametrize("learner", ["shared", "independent"])
def test_action_mask_rules_out_blocked_moves_everywhere(learner):
    """The greedy choice, the network's forward (what TorchRL's loss bootstraps from) and ε's
    random actions never take an action the observation marks blocked."""
    cfg = dataclasses.replace(SMALL, learner=learner, mask_blocked=True, eps_start=1.0, eps_end=1.0)
    agent = DQNLearner(D, A, 3, cfg, seed=0, action_mask=MASK)
    obs = _masked_obs(200, 3, blocked=[0, 2])  # actions 0 and 20 blocked, 5 and 26 allowed
    for q in (agent.qnet(obs), agent.qnet.q_values(obs)):
        assert torch.all(q[..., [0, 20]] == MASKED_Q)
        assert torch.all(q[..., [5, 26]] > MASKED_Q)
    taken = agent.act(obs, explore=True)  # ε = 1: every action random
    assert not torch.isin(taken, torch.tensor([0, 20])).any()
    assert len(taken.unique()) == A - 2  # every other action is drawn
    unmasked = DQNLearner(
        D, A, 3, dataclasses.replace(cfg, mask_blocked=False), seed=0, action_mask=MASK
    )
    assert torch.isin(unmasked.act(obs, explore=True), torch.tensor([0, 20])).any()


def test_action_mask_changes_the_bootstrap_action():
    """The TD target bootstraps from the best *allowed* next action."""
    cfg = dataclasses.replace(SMALL, mask_blocked=True, loss="l2", gamma=0.9, double_dqn=False)
    agent = DQNLearner(D, A, 1, cfg, seed=0, action_mask=MASK)
    item = one_transition(1, terminated=False, steps=[1], reward=[1.0])
    item.obs[..., 1:5] = 0.0
    item.next_obs[..., 1:5] = 1.0  # every listed action blocked after the move
    agent.add(item)
    q_taken = agent.qnet.q_values(item.obs).gather(-1, item.action[..., None])[..., 0]
    params = agent.loss_module.target_value_network_params
    last_bias = [v for k, v in params.items(True, True) if k[-1] == "bias"][-1]
    last_bias.data[..., 0] += 100.0  # unmasked, blocked action 0 would be the best by far
    with params.to_module(agent.loss_module.value_network):
        raw = agent.qnet.mlp(item.next_obs)  # the target net's values before the mask
    raw = agent.qnet._head(raw)
    allowed = [a for a in range(A) if a not in MASK.actions]
    assert raw[..., 0].item() > raw[..., allowed].max().item() + 50
    target = item.reward + 0.9 * raw[..., allowed].max(-1).values
    assert agent.update()["loss"] == pytest.approx(
        (q_taken - target).pow(2).mean().item(), rel=1e-5
    )


def test_mask_blocked_needs_a_mask():
    with pytest.raises(ValueError, match="action_mask"):
        make_qnet(D, A, 1, dataclasses.replace(SMALL, mask_blocked=True))
