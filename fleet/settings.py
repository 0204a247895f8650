"""Training settings: one typed object, documented field by field.

Settings come from the scenario's ``training:`` section, then the command line (which wins).
``dqn:`` holds the learner's own settings (:class:`fleet.algorithms.DQNConfig`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from fleet.algorithms import DQNConfig
from fleet.scenario import Scenario, ScenarioError, _format_error

DEFAULT_STEPS = 150_000


class TrainSettings(BaseModel):
    """How ``fleet train`` trains. A budget is ``steps`` or ``episodes`` (the first reached
    ends the run when both are set; neither = ``DEFAULT_STEPS`` steps)."""

    model_config = ConfigDict(extra="forbid")

    learner: Literal["shared", "independent"] = "shared"
    """One Q-network for all UAVs, or one per UAV. Carried into the run name and plots."""
    seed: int = Field(0, ge=0)
    """Seeds networks, exploration, replay sampling and every env copy's layouts."""
    steps: int | None = Field(None, ge=1)
    """Budget in env steps, summed over the parallel env copies (one call of env.step = 1)."""
    episodes: int | None = Field(None, ge=1)
    """Budget in finished episodes."""
    n_envs: int = Field(8, ge=1)
    """Env copies stepped together; their agents share one batched forward pass."""
    device: str = "cpu"
    """Torch device of the learner (``cpu``, ``cuda``, ``cuda:1``); envs run on the CPU."""
    epsilon_unit: Literal["steps", "episodes"] = "steps"
    """Whether ``dqn.eps_anneal_steps`` counts env steps or finished episodes (paper: 4000
    episodes)."""
    curriculum: bool = True
    """Play the scenario's curriculum stages (from the first); false = the scenario as written."""
    window: int = Field(100, ge=1)
    """Episodes in the moving window of the progress bar and the logged rates."""
    validate_every: int = Field(10_000, ge=0)
    """Env steps between greedy validations once the last curriculum stage is played
    (0 = never). The Q-network that validates best is the run's model (model.pt) and the one
    evaluated at the end: DQN's greedy policy swings from one update to the next, and the
    validation seeds are a range used neither in training nor in the final evaluation."""
    validate_episodes: int = Field(50, ge=1)
    """Greedy episodes per validation."""
    eval_episodes: int = Field(100, ge=0)
    """Greedy episodes on unseen seeds at the end of the run (summary.json, paths.png)."""
    checkpoint_seconds: float = Field(60.0, gt=0)
    """Wall-clock seconds between checkpoints (one is also written at the end)."""
    checkpoint_buffer: bool = True
    """Save the replay buffer in checkpoints, so a resumed run continues from the same data."""
    threads: int = Field(1, ge=1)
    """torch CPU threads. 1 is fastest for these small networks: with 2 threads on a busy
    2-core machine one update was measured 25x slower (35 ms against 1.3 ms)."""
    dqn: dict[str, Any] = {}
    """Learner settings, see DQNConfig (gamma, lr, batch_size, n_step, double_dqn, ...)."""

    @model_validator(mode="after")
    def _check_dqn(self) -> TrainSettings:
        self.dqn_config()
        return self

    def dqn_config(self) -> DQNConfig:
        names = {f.name for f in dataclasses.fields(DQNConfig)}
        unknown = sorted(set(self.dqn) - names)
        if unknown:
            raise ValueError(f"dqn.{unknown[0]}: unknown key")
        if "learner" in self.dqn:
            raise ValueError("dqn.learner: set 'learner' at the top of training:, not in dqn:")
        try:
            return DQNConfig(**{**self.dqn, "learner": self.learner})
        except (TypeError, ValueError) as exc:
            raise ValueError(str(exc).replace("DQNConfig.", "dqn.")) from None

    @property
    def budget_steps(self) -> int | None:
        if self.steps is None and self.episodes is None:
            return DEFAULT_STEPS
        return self.steps


def resolve_settings(scenario: Scenario, overrides: dict[str, Any]) -> TrainSettings:
    """The scenario's ``training:`` merged with ``overrides`` (command line, not None)."""
    data = dict(scenario.training)
    cli = {k: v for k, v in overrides.items() if v is not None}
    if "dqn" in cli:
        data["dqn"] = {**data.get("dqn", {}), **cli.pop("dqn")}
    if "steps" in cli or "episodes" in cli:  # a budget on the command line replaces the file's
        data.pop("steps", None)
        data.pop("episodes", None)
    data.update(cli)
    try:
        return TrainSettings.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        if err["loc"] == ():  # raised by _check_dqn: "dqn.<field>: problem"
            msg = err["msg"].removeprefix("Value error, ")
            key, _, problem = msg.partition(": ")
            if " " in key:  # "dqn.<field> must be ...": the field, then the problem
                key, _, problem = msg.partition(" ")
        else:
            key, problem = _format_error(err)
        origin = "command line" if key.split(".")[0] in cli else scenario.source
        raise ScenarioError(origin, f"training.{key}" if key else "training", problem) from None
