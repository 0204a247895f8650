"""Training settings: one typed object, documented field by field.

Settings come from the scenario's ``training:`` section, then the command line (which wins).
``dqn:`` holds the learner's own settings (:class:`fleet.algorithms.DQNConfig`).
"""

from __future__ import annotations

from typing import Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, StrictBool, ValidationError, model_validator

from fleet.algorithms import DQNConfig
from fleet.algorithms.config import LearnerKind
from fleet.envs.scenario import MAX_SEED, Int, Real, Scenario, ScenarioError, format_error

DEFAULT_STEPS = 150_000
MAX_ENVS = 1_024
#: the learners ``fleet train --learner`` and ``fleet compare --learners`` offer (named once, in
#: ``fleet.algorithms.config``)
Learner = LearnerKind


class TrainSettings(BaseModel):
    """How ``fleet train`` trains. A budget is ``steps`` or ``episodes`` (the first reached
    ends the run when both are set; neither = ``DEFAULT_STEPS`` steps)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    learner: Learner = "shared"
    """``shared``: one Q-network for all UAVs; ``independent``: one per UAV; ``vdn`` / ``qmix``:
    value decomposition (TorchRL's ``VDNMixer`` / ``QMixer`` and ``QMixerLoss``): the UAVs'
    Q-network (shared, unless ``dqn.mixer_shared: false``) learns through a team value, VDN's
    the sum of the live UAVs' values, QMIX's a monotonic mix of them conditioned on the env's
    global state (width ``dqn.mixing_embed_dim``), from the team reward: the sum of the UAVs'
    rewards (the same whether ``rewards.team`` is on or off, as that pays each flying UAV the
    mean). Acting is each UAV's own greedy choice for all four. Carried into the run name and
    plots."""
    seed: Int = Field(0, ge=0, le=MAX_SEED)
    """Seeds networks, exploration, replay sampling and every env copy's layouts."""
    steps: Int | None = Field(None, ge=1)
    """Budget in env steps, summed over the parallel env copies (one call of env.step = 1)."""
    episodes: Int | None = Field(None, ge=1)
    """Budget in finished episodes."""
    n_envs: Int = Field(8, ge=1, le=MAX_ENVS)
    """Env copies stepped together; their agents share one batched forward pass."""
    device: str = "cpu"
    """Torch device of the learner (``cpu``, ``cuda``, ``cuda:1``); envs run on the CPU."""
    epsilon_unit: Literal["steps", "episodes"] = "steps"
    """Whether ``dqn.eps_anneal_steps`` counts env steps or finished episodes (paper: 4000
    episodes)."""
    curriculum: StrictBool = True
    """Play the scenario's curriculum stages (from the first); false = the scenario as written."""
    window: Int = Field(100, ge=1)
    """Episodes in the moving window of the progress bar and the logged rates."""
    validate_every: Int = Field(10_000, ge=0)
    """Env steps between greedy validations once the last curriculum stage is played
    (0 = never). The Q-network that validates best is the run's model (model.pt) and the one
    evaluated at the end: DQN's greedy policy swings from one update to the next, and the
    validation seeds are a range used neither in training nor in the final evaluation."""
    validate_episodes: Int = Field(50, ge=1)
    """Greedy episodes per validation."""
    eval_episodes: Int = Field(100, ge=0)
    """Greedy episodes on unseen seeds at the end of the run (summary.json, paths.png)."""
    checkpoint_seconds: Real = Field(60.0, gt=0)
    """Wall-clock seconds between checkpoints (one is also written at the end)."""
    checkpoint_buffer: StrictBool = True
    """Save the replay buffer in checkpoints, so a resumed run continues from the same data."""
    threads: Int = Field(1, ge=1, le=1_024)
    """torch CPU threads. 1 is fastest for these small networks: with 2 threads on a busy
    2-core machine one update was measured 25x slower (35 ms against 1.3 ms)."""
    dqn: dict[str, Any] = {}
    """Learner settings, see DQNConfig (gamma, lr, batch_size, n_step, double_dqn, ...)."""

    @model_validator(mode="after")
    def _check_dqn(self) -> TrainSettings:
        self.dqn_config()
        return self

    def dqn_config(self) -> DQNConfig:
        for field, problem in dqn_problems(self.dqn, self.learner):
            raise ValueError(f"dqn.{field}: {problem}")
        return DQNConfig(**{**self.dqn, "learner": self.learner})

    @property
    def budget_steps(self) -> int | None:
        if self.steps is None and self.episodes is None:
            return DEFAULT_STEPS
        return self.steps


def dqn_problems(dqn: dict[str, Any], learner: str) -> list[tuple[str, str]]:
    """Every ``(field, problem)`` of the ``dqn:`` settings of a ``learner`` run."""
    first = [("learner", "set 'learner' at the top of training:, not in dqn:")] \
        if "learner" in dqn else []
    values = {k: v for k, v in dqn.items() if k != "learner"}
    return first + DQNConfig.problems({**values, "learner": learner})


def _merged(training: dict[str, Any], overrides: dict[str, Any]) -> tuple[dict, dict]:
    """``training`` with the command line's ``overrides`` (those not None) merged in, and the
    overrides that replaced a key (to say where an error came from)."""
    data = dict(training)
    cli = {k: v for k, v in overrides.items() if v is not None}
    if "dqn" in cli:
        data["dqn"] = {**data.get("dqn", {}), **cli.pop("dqn")}
    if "steps" in cli or "episodes" in cli:  # a budget on the command line replaces the file's
        data.pop("steps", None)
        data.pop("episodes", None)
    data.update(cli)
    return data, cli


def settings_errors(training: Any, source: str,
                    overrides: dict[str, Any] | None = None) -> list[ScenarioError]:
    """Every error of the settings ``fleet train`` would train with: the scenario's
    ``training:`` section (from the file ``source``) with the command line's ``overrides``.
    ``fleet scenarios validate`` prints them all; :func:`resolve_settings` raises the first."""
    if not isinstance(training, dict):
        return []  # the scenario's own schema says that training: must be a mapping
    data, cli = _merged(training, overrides or {})

    def error(key: str, problem: str) -> ScenarioError:
        origin = "command line" if key.split(".")[0] in cli else source
        return ScenarioError(origin, f"training.{key}", problem)

    try:
        TrainSettings.model_validate(data)
        return []
    except ValidationError as exc:  # the model's own dqn check (loc ()) is redone below
        errors = [error(*format_error(e)) for e in exc.errors() if e["loc"] != ()]
    learner = data.get("learner", "shared")
    if isinstance(data.get("dqn"), dict):
        learner = learner if learner in get_args(Learner) else "shared"
        errors += [error(f"dqn.{f}", p) for f, p in dqn_problems(data["dqn"], learner)]
    return errors


def fit_errors(scenario: Scenario,
               overrides: dict[str, Any] | None = None) -> list[ScenarioError]:
    """The errors of valid settings that do not fit ``scenario`` (its ``training:`` with the
    command line's ``overrides``): a teammate mask where the observation lists no teammates."""
    data, cli = _merged(scenario.training or {}, overrides or {})
    radius = (data.get("dqn") or {}).get("mask_teammates", 0.0)
    listed = min(scenario.sensing.neighbors, scenario.n_agents - 1)
    if radius and listed == 0:
        origin = "command line" if "dqn" in cli else scenario.source
        return [ScenarioError(origin, "training.dqn.mask_teammates",
                              "the observation lists no teammates (a single UAV, or "
                              "sensing.neighbors 0): set it to 0")]
    return []


def resolve_settings(scenario: Scenario, overrides: dict[str, Any]) -> TrainSettings:
    """The scenario's ``training:`` merged with ``overrides`` (command line, not None); the
    first of :func:`settings_errors` is raised."""
    errors = settings_errors(scenario.training, scenario.source, overrides)
    errors = errors or fit_errors(scenario, overrides)
    if errors:
        raise errors[0]
    return TrainSettings.model_validate(_merged(scenario.training, overrides)[0])
