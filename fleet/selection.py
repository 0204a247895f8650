"""Validation and model selection: greedy episodes on the validation seeds while a run trains,
and the Q-network weights that did best, which ``model.pt`` keeps.

A validation scores ``success_rate - crashed_rate`` (a crash costs twice); a tie goes to the
later weights. :func:`time_to_quality` reads the validations as the first that met a bar.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass, field
from typing import Any

import torch

from fleet.envs.scenario import Scenario
from fleet.evaluate import evaluate, valid_seed
from fleet.learners import Learner
from fleet.policy import Policy
from fleet.settings import TrainSettings


def time_to_quality(
    validations: list[dict[str, Any]], success: float, crashed: float
) -> dict[str, Any]:
    """The env steps and wall seconds of the first of ``validations`` (rows of ``env_steps``,
    ``wall_seconds``, ``success_rate``, ``crashed_rate``, in order) with a success rate of at
    least ``success`` and a crash rate of at most ``crashed``; None for both when none was."""
    bar = {"success_at_least": success, "crashed_at_most": crashed}
    for row in validations:
        if row["success_rate"] >= success and row["crashed_rate"] <= crashed:
            return {**bar, "env_steps": row["env_steps"], "wall_seconds": row["wall_seconds"]}
    return {**bar, "env_steps": None, "wall_seconds": None}


def validation_weights(learner: Learner, which: str) -> contextlib.AbstractContextManager[Any]:
    """The weights that validate (``training.model_weights``): the online Q-network's, or in
    this context its target network's."""
    if which == "target":
        return learner.target_weights()
    return contextlib.nullcontext()


def validate(
    policy: Policy, qnet: torch.nn.Module, scenario: Scenario, settings: TrainSettings
) -> tuple[dict[str, float], dict[str, torch.Tensor]]:
    """The rates of ``policy`` (greedy on ``qnet``) over the run's validation episodes (final
    stage, seeds :func:`fleet.evaluate.valid_seed` of the run's seed), and a CPU copy of the
    weights that flew them."""
    s = settings
    result = evaluate(
        policy, scenario.final, s.validate_episodes, s.seed, n_envs=s.n_envs, seed_of=valid_seed
    )
    weights = {k: v.detach().cpu().clone() for k, v in qnet.state_dict().items()}
    return result.rates(), weights


@dataclass
class ModelSelection:
    """When the run validates (every ``every`` env steps, on the final stage) and the best
    validation so far: its score, env steps, rates and Q-network weights."""

    every: int
    best: dict[str, Any] = field(
        default_factory=lambda: {"score": None, "env_steps": None, "rates": None, "qnet": None}
    )
    #: one row per validation, in order: env_steps, wall_seconds, success_rate, crashed_rate
    validations: list[dict[str, Any]] = field(default_factory=list)
    validated_at: int | None = None  # env steps of the last validation
    next_at: int | None = None  # env steps of the next one (default: ``every``)

    def __post_init__(self) -> None:
        if self.next_at is None:
            self.next_at = self.every

    def due(self, env_steps: int, final: bool) -> bool:
        return bool(self.every) and final and env_steps >= self.next_at

    def due_at_end(self, env_steps: int, final: bool) -> bool:
        """Whether the last weights still have to compete (not validated at these steps)."""
        return bool(self.every) and final and self.validated_at != env_steps

    def start(self, env_steps: int) -> None:
        """A validation at ``env_steps`` begins: the next one is due one period later."""
        self.validated_at = env_steps
        while self.next_at <= env_steps:
            self.next_at += self.every

    def record(
        self,
        env_steps: int,
        wall_seconds: float,
        rates: dict[str, float],
        weights: dict[str, torch.Tensor],
    ) -> bool:
        """Add a validation's rates (of ``weights``); True when it is the best so far."""
        score = rates["success_rate"] - rates["crashed_rate"]  # a crash costs twice
        improved = self.best["score"] is None or score >= self.best["score"]
        self.validations.append(
            {
                "env_steps": env_steps,
                "wall_seconds": wall_seconds,
                "success_rate": rates["success_rate"],
                "crashed_rate": rates["crashed_rate"],
            }
        )
        if improved:
            self.best = {"score": score, "env_steps": env_steps, "rates": rates, "qnet": weights}
        return improved

    def chosen_by(self, kind: str) -> str:
        """How model.pt's weights were chosen (``kind``: which policy validated)."""
        if self.best["env_steps"] is None:
            return "last weights"
        return f"best greedy validation{kind} (success - crashes)"

    def state(self) -> dict[str, Any]:
        """The checkpoint's entries (weights_only loading: the rates and rows as JSON text)."""
        return {
            "best": {
                "score": self.best["score"],
                "env_steps": self.best["env_steps"],
                "rates": json.dumps(self.best["rates"]),
                "qnet": self.best["qnet"],
            },
            "next_validation": self.next_at,
            "validated_at": -1 if self.validated_at is None else self.validated_at,
            "validations": json.dumps(self.validations),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        best = state["best"]
        self.best = {**best, "rates": json.loads(best["rates"])}
        self.next_at = int(state["next_validation"])
        self.validated_at = None if state["validated_at"] < 0 else int(state["validated_at"])
        self.validations = json.loads(state.get("validations", "[]"))  # older checkpoints: none
