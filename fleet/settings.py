"""Training and evaluation settings: typed objects, documented field by field.

Settings come from the scenario's ``training:`` section, then the command line (which wins).
Each is defined once: the learner's (``learner`` and ``dqn:``) as the fields of
:class:`fleet.algorithms.DQNConfig` (default, help and bounds in their metadata), the others as
the fields of :class:`TrainSettings` and :class:`EvalSettings` below (their docstrings are their
help). From these definitions come the model of ``dqn:`` (:data:`DQNSettings`), every check of a
scenario's ``training:`` and the command line's options (:func:`fleet.cli.add_setting_options`),
which check a value through the same field and word its problem the same way.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union, get_args, get_origin, get_type_hints

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    FieldSerializationInfo,
    PlainValidator,
    StrictBool,
    ValidationError,
    ValidationInfo,
    create_model,
    field_serializer,
    field_validator,
)
from pydantic_core import PydanticCustomError

from fleet.algorithms import DQNConfig
from fleet.algorithms.config import MIXER_LEARNERS, LearnerKind
from fleet.envs.scenario import MAX_SEED, Int, Real, Scenario, ScenarioError, format_error

DEFAULT_STEPS = 150_000
MAX_ENVS = 1_024
#: env copies stepped together, in training and in evaluation
DEFAULT_ENVS = 8
#: the learners ``fleet train --learner`` and ``fleet compare --learners`` offer (named once, in
#: ``fleet.algorithms.config``)
Learner = LearnerKind


# ---------------------------------------------------------------------- problems, worded once
def out_of_bounds(value: int, ge: int | None = None, le: int | None = None) -> str | None:
    """What is wrong with the whole number ``value`` given the bounds ``ge`` and ``le`` (None:
    nothing), in the words of a setting's and of a command line option's problem."""
    if ge is not None and value < ge:
        return f"must be at least {ge}, got {value}"
    if le is not None and value > le:
        return f"must be at most {le}, got {value}"
    return None


_BOUND_ERRORS = {"greater_than_equal": "ge", "less_than_equal": "le"}
#: the type of the errors of the ``dqn:`` checks: each says the value it got itself
_WORDED = "dqn_setting"


def problem(err: Mapping[str, Any]) -> tuple[str, str]:
    """``(key, problem)`` of one pydantic error: :func:`format_error`'s, but the ``dqn:`` checks'
    own words, and the bounds of a whole number worded by :func:`out_of_bounds`."""
    key, text = format_error(dict(err))
    if err["type"] == _WORDED:
        return key, err["msg"]
    side = _BOUND_ERRORS.get(err["type"])
    if side and isinstance(err.get("input"), int):
        text = out_of_bounds(err["input"], **{side: err["ctx"][side]}) or text
    return key, text


def setting_problem(model: type[BaseModel], name: str, value: Any) -> str | None:
    """The problem of ``value`` as the setting ``name`` of ``model`` (None: none), the words a
    file's value gets (for a command line option)."""
    try:
        model.model_validate({name: value})
    except ValidationError as exc:
        return next((problem(e)[1] for e in exc.errors() if e["loc"][:1] == (name,)), None)
    return None


# ---------------------------------------------------------------------- the greedy rule
def rule_field(default: float, *, unit: str, le: float, help: str) -> Any:
    """A field of :class:`GreedyRule`: its ``default``, its ``unit`` (also the end of its
    name), its bounds ``[0, le]`` and its ``help`` (a first sentence that sums it up)."""
    return dataclasses.field(
        default=default, metadata={"unit": unit, "ge": 0.0, "le": le, "help": help}
    )


@dataclass(frozen=True)
class GreedyRule:
    """How the greedy policy (:mod:`fleet.policy`) breaks the near-ties of its Q-values; all 0
    is the plain argmax. Each field is defined here once: default, unit, bounds and help make
    the model of a scenario's ``training.greedy:`` (:data:`GreedySettings`) and the
    ``fleet eval`` / ``fleet render`` options (:data:`EvalSettings`). Applies where the greedy
    policy flies: validation (unless ``training.validate_tie_breaks`` is false), evaluation,
    rendering; never in exploration or the TD target."""

    direct_q: float = rule_field(
        0.0,
        unit="Q",
        le=10.0,
        help="Among the moves within this of the best Q-value, fly the one ending nearest the "
        "target (0 = plain argmax).\n\nThe end is the commanded move plus the wind's drift, "
        "both read from the observation; masked moves, hover and moves without "
        "``hold_clear_cells`` / ``hold_side_cells`` free never qualify. Breaks the ties of the "
        "step cost (every shortest-in-steps flight costs the same) towards the straight line.",
    )
    hold_q: float = rule_field(
        0.0,
        unit="Q",
        le=10.0,
        help="Keep the last commanded move while its Q-value is within this of the best "
        "(0 = off).\n\nA tie-break against zig-zags between near-equal moves; a masked move or "
        "hover is never held, and the ``hold_*`` gates below must all let it through.",
    )
    hold_angle_deg: float = rule_field(
        0.0,
        unit="deg",
        le=180.0,
        help="Hold the last move only while its flight over ground points within this many "
        "degrees of the target (0 = any direction).\n\nThe flight over ground is the commanded "
        "move plus the wind's drift: a few long legs in a crosswind instead of a correction "
        "every step.",
    )
    hold_ahead_cells: float = rule_field(
        0.0,
        unit="cells",
        le=32.0,
        help="Hold the last move only while the target lies at least this many cells ahead on "
        "every axis the move flies along (0 = off).\n\nA held move then carries no coordinate "
        "past the target; without it the angle hold zig-zags in calm air.",
    )
    hold_clear_cells: float = rule_field(
        0.0,
        unit="cells",
        le=32.0,
        help="Free cells a held or direct move needs along its ray (0 = anywhere).\n\nRead from "
        "the observation's ray in that direction, so at most ``sensing.ray_range``; near an "
        "obstacle the plain argmax flies.",
    )
    hold_side_cells: float = rule_field(
        0.0,
        unit="cells",
        le=32.0,
        help="Free cells a held or direct move needs along its diagonal towards the side a "
        "crosswind drifts it to (0 = anywhere).\n\nLooked at where the wind drifts the UAV "
        "at least 0.1 cells a step across the move; at most ``sensing.ray_range``.",
    )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The settings' names: keys of ``training.greedy:`` and ``fleet eval`` options."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_settings(cls, values: Mapping[str, Any] | BaseModel) -> GreedyRule:
        """The rule of a ``training.greedy:`` section (a mapping or its model); keys left out
        are the defaults."""
        if isinstance(values, BaseModel):
            values = values.model_dump()
        return cls(**{k: float(v) for k, v in values.items() if k in cls.names() and v is not None})

    def with_overrides(self, **overrides: float | None) -> GreedyRule:
        """This rule with the ``overrides`` that are not None (a command line's options)."""
        given = {k: float(v) for k, v in overrides.items() if v is not None}
        return dataclasses.replace(self, **given)

    @property
    def is_plain(self) -> bool:
        """Whether this rule is the plain argmax (every tie-break off)."""
        return self == GreedyRule()

    def label(self) -> str:
        """The policy in words, as tables and summaries name it: ``plain argmax`` or
        ``argmax + tie-breaks (direct_q 0.16, hold_q 0.32, ...)`` (the settings that are on)."""
        on = [f"{k} {v:g}" for k, v in self.to_json().items() if v]
        return f"argmax + tie-breaks ({', '.join(on)})" if on else PLAIN_ARGMAX

    def to_json(self) -> dict[str, float]:
        return dataclasses.asdict(self)


#: how tables and summaries name the greedy policy without tie-breaks
PLAIN_ARGMAX = "plain argmax"
#: the ``GreedyRule`` settings counted in cells along the observation's rays
RAY_SETTINGS = ("hold_clear_cells", "hold_side_cells")
#: the greedy rule's keys of old (fields of ``training.dqn:`` until issue 24) -> its keys now
#: (in ``training.greedy:``); old run folders are read through them
LEGACY_RULE_KEYS = {
    "hold": "hold_q",
    "hold_clear": "hold_clear_cells",
    "hold_side": "hold_side_cells",
    "hold_angle": "hold_angle_deg",
    "hold_ahead": "hold_ahead_cells",
    "direct": "direct_q",
}


def _greedy_model(name: str, optional: bool, doc: str) -> type[BaseModel]:
    """A pydantic model with a field per :class:`GreedyRule` field (its bounds and help; its
    default, or None where ``optional``: an option that overrides a run's rule)."""
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(GreedyRule):
        meta = f.metadata
        text = meta["help"] + (
            " Instead of the run's own (its training.greedy)." if optional else ""
        )
        kind = Real | None if optional else Real
        fields[f.name] = (
            kind,
            Field(None if optional else f.default, ge=meta["ge"], le=meta["le"], description=text),
        )
    return create_model(
        name, __config__=ConfigDict(extra="forbid", allow_inf_nan=False), __doc__=doc, **fields
    )


GreedySettings = _greedy_model(
    "GreedySettings", False, "The greedy policy's tie-breaks: the fields of GreedyRule."
)


# ---------------------------------------------------------------------- dqn: from DQNConfig
_DQN_FIELDS = {f.name: f for f in dataclasses.fields(DQNConfig)}
#: a bound of a setting: its value and how a problem names it (``batch_size (256)``)
Bound = tuple[Any, str]
Check = Callable[[Any, Mapping[str, Any]], "str | None"]


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _bound(meta: Mapping[str, Any], side: str, data: Mapping[str, Any]) -> Bound | None:
    """The bound ``side`` (``ge``, ``gt``, ``le``) of a field's ``meta``: a number, or another
    field's value in the settings validated so far (``data``), else that field's own bound."""
    bound = meta.get(side)
    if isinstance(bound, str):
        if bound in data:
            return data[bound], f"{bound} ({data[bound]})"
        bound = _DQN_FIELDS[bound].metadata.get(side)
    return None if bound is None else (bound, str(bound))


def _choice_check(choices: tuple[Any, ...]) -> Check:
    def check(value: Any, _data: Mapping[str, Any]) -> str | None:
        return None if value in choices else f"must be one of {list(choices)}, got {value!r}"

    return check


def _bool_check(value: Any, _data: Mapping[str, Any]) -> str | None:
    return None if isinstance(value, bool) else "must be true or false"


def _int_check(meta: Mapping[str, Any]) -> Check:
    def check(value: Any, data: Mapping[str, Any]) -> str | None:
        low, high = _bound(meta, "ge", data), _bound(meta, "le", data)
        if not (_is_int(value) and (low is None or value >= low[0])):
            return f"must be an integer{f' >= {low[1]}' if low else ''}, got {value!r}"
        if high is not None and value > high[0]:
            return f"must be an integer <= {high[1]}, got {value!r}"
        return None

    return check


def _number_check(meta: Mapping[str, Any]) -> Check:
    def check(value: Any, data: Mapping[str, Any]) -> str | None:
        open_low = "gt" in meta
        low, high = _bound(meta, "gt" if open_low else "ge", data), _bound(meta, "le", data)
        ok = _is_real(value) and (low is None or (value > low[0] if open_low else value >= low[0]))
        if ok and (high is None or value <= high[0]):
            return None
        lower = f"{'(' if open_low else '['}{low[1]}" if low else "(-inf"
        upper = f"{high[1]}]" if high else "inf)"
        return f"must be a number in {lower}, {upper}, got {value!r}"

    return check


def _ints_check(meta: Mapping[str, Any]) -> Check:
    most, ge, le = meta["max_len"], meta["ge"], meta["le"]

    def check(value: Any, _data: Mapping[str, Any]) -> str | None:
        ok = (
            isinstance(value, (list, tuple))
            and len(value) <= most
            and all(_is_int(v) and ge <= v <= le for v in value)
        )
        return (
            None
            if ok
            else (f"must be a list of at most {most} integers, each in [{ge}, {le}], got {value!r}")
        )

    return check


def _optional(check: Check) -> Check:
    return lambda value, data: None if value is None else check(value, data)


def _check(field: dataclasses.Field, hint: Any) -> Check:
    """The check of one ``DQNConfig`` field from its type ``hint`` and its metadata."""
    args = get_args(hint)
    if get_origin(hint) in (Union, types.UnionType) and type(None) in args:
        (inner,) = [a for a in args if a is not type(None)]
        return _optional(_check(field, inner))
    if get_origin(hint) is Literal:
        return _choice_check(args)
    if hint is bool:
        return _bool_check
    if hint is int:
        return _int_check(field.metadata)
    if hint is float:
        return _number_check(field.metadata)
    if get_origin(hint) is tuple and args == (int, ...):
        return _ints_check(field.metadata)
    raise TypeError(f"DQNConfig.{field.name}: no check for a {hint}")


def _validator(check: Check) -> PlainValidator:
    def validate(value: Any, info: ValidationInfo) -> Any:
        found = check(value, info.data)
        if found:
            raise PydanticCustomError(_WORDED, found)
        return value  # as written: the learner gets exactly the file's values

    return PlainValidator(validate)


def _at_the_top(value: Any, _data: Mapping[str, Any]) -> str:
    return "set 'learner' at the top of training:, not in dqn:"


def _moved(new: str) -> Check:
    def check(value: Any, _data: Mapping[str, Any]) -> str:
        return f"the greedy tie-breaks moved out of dqn:: write training.greedy.{new}"

    return check


def _dqn_model() -> type[BaseModel]:
    """The model of ``training.dqn:``: a field per field of ``DQNConfig`` (its default, help and
    checks), ``learner`` refused (it is set at the top of ``training:``), and the greedy rule's
    old keys refused with their new one (:data:`LEGACY_RULE_KEYS`)."""
    hints = get_type_hints(DQNConfig)
    fields: dict[str, Any] = {}
    for name, f in _DQN_FIELDS.items():
        check = _at_the_top if name == "learner" else _check(f, hints[name])
        default = None if name == "learner" else f.default
        fields[name] = (
            Annotated[Any, _validator(check)],
            Field(default, description=f.metadata["help"]),
        )
    for old, new in LEGACY_RULE_KEYS.items():
        fields[old] = (
            Annotated[Any, _validator(_moved(new))],
            Field(None, description=f"Moved: training.greedy.{new}.", exclude=True),
        )
    return create_model(
        "DQNSettings",
        __config__=ConfigDict(extra="forbid"),
        __doc__="The learner's settings: the fields of DQNConfig.",
        **fields,
    )


DQNSettings = _dqn_model()


def _dqn_field(name: str) -> Any:
    """A ``TrainSettings`` field that is ``DQNConfig``'s field ``name`` (default and help)."""
    f = _DQN_FIELDS[name]
    return Field(f.default, description=f.metadata["help"])


# ---------------------------------------------------------------------- the device
DEVICE_WORDS = "not a torch device (cpu, cuda, cuda:1)"


def is_torch_device(name: str) -> bool:
    """Whether torch reads ``name`` as a device (``cpu``, ``cuda:1``; not ``tpu``)."""
    if name == "cpu":
        return True  # no torch import for the default
    import torch

    try:
        torch.device(name)
    except (RuntimeError, ValueError, TypeError):
        return False
    return True


def device_problem(name: str) -> str | None:
    """What keeps a learner from running on the torch device ``name`` on this machine (None:
    nothing): ``fleet train`` and ``fleet settings`` refuse it alike."""
    if name == "cpu":
        return None
    import torch

    if not is_torch_device(name):
        return DEVICE_WORDS
    dev = torch.device(name)
    if dev.type == "cpu":
        return None
    backend = getattr(torch, dev.type, None)
    available = getattr(backend, "is_available", None)
    if not callable(available) or not available():
        return f"{dev.type.upper() if dev.type == 'cuda' else dev.type} is not available here"
    count = getattr(backend, "device_count", None)
    if dev.index is not None and callable(count) and dev.index >= count():
        return f"no {dev.type} device {dev.index} here ({count()} found)"
    return None


# ---------------------------------------------------------------------- training and evaluation
class TrainSettings(BaseModel):
    """How ``fleet train`` trains. A budget is ``steps`` or ``episodes`` (the first reached
    ends the run when both are set; neither = ``DEFAULT_STEPS`` steps)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, use_attribute_docstrings=True)

    learner: Learner = _dqn_field("learner")
    seed: Int = Field(0, ge=0, le=MAX_SEED)
    """Seed of networks, exploration, replay sampling and every env copy's layouts."""
    steps: Int | None = Field(None, ge=1)
    """Budget in env steps, summed over the parallel env copies (one call of env.step = 1)."""
    episodes: Int | None = Field(None, ge=1)
    """Budget in finished episodes."""
    n_envs: Int = Field(DEFAULT_ENVS, ge=1, le=MAX_ENVS)
    """Env copies stepped together; their agents share one batched forward pass."""
    device: str = "cpu"
    """Torch device of the learner (``cpu``, ``cuda``, ``cuda:1``); envs run on the CPU. A run
    is refused before it starts on a device this machine does not have."""
    epsilon_unit: Literal["steps", "episodes"] = "steps"
    """Whether ``dqn.eps_anneal_steps`` counts env steps or finished episodes (paper: 4000
    episodes)."""
    curriculum: StrictBool = True
    """Play the scenario's curriculum stages (from the first); false = the scenario as written."""
    window: Int = Field(100, ge=1)
    """Episodes in the moving window of the progress bar and the logged rates."""
    validate_every: Int = Field(10_000, ge=0)
    """Env steps between greedy validations once the last curriculum stage is played
    (0 = never).

    The Q-network that validates best is the run's model (model.pt) and the one evaluated at
    the end: DQN's greedy policy swings from one update to the next, and the validation seeds
    are a range used neither in training nor in the final evaluation."""
    validate_episodes: Int = Field(50, ge=1)
    """Greedy episodes per validation."""
    model_weights: Literal["online", "target"] = "online"
    """Which weights are validated and can become model.pt: the online Q-network, or its
    target network (with ``dqn.target_update: soft``, a Polyak average of the online weights
    over about 1 / ``tau`` gradient steps, which swings less from one update to the next)."""
    validate_tie_breaks: StrictBool = True
    """Validate with the greedy tie-breaks of ``greedy:``, as the evaluation flies; false = the
    validations that pick the kept model fly the plain argmax, and the tie-breaks only the
    evaluation, ``fleet eval`` and ``fleet render``. The argmax is
    the harder test of a Q-network: where the tie-breaks lift every validation near 100 % of
    100 plants, picking the best of them is mostly luck."""
    quality_success: Real = Field(0.95, ge=0, le=1)
    quality_crashed: Real = Field(0.02, ge=0, le=1)
    """The bar of "time to quality": summary.json names the first validation whose success
    rate is at least ``quality_success`` with at most ``quality_crashed`` of the flights
    crashed, and the env steps and wall time it took (null when none was)."""
    eval_episodes: Int = Field(100, ge=0)
    """Greedy episodes on unseen seeds at the end of the run (summary.json, paths.png)."""
    checkpoint_seconds: Real = Field(60.0, gt=0)
    """Wall-clock seconds between checkpoints (one is also written at the end)."""
    checkpoint_buffer: StrictBool = True
    """Save the replay buffer in checkpoints, so a resumed run continues from the same data."""
    threads: Int = Field(1, ge=1, le=1_024)
    """torch CPU threads. 1 is fastest for these small networks: with 2 threads on a busy
    2-core machine one update was measured 25x slower (35 ms against 1.3 ms)."""
    dqn: DQNSettings = Field(default_factory=DQNSettings)  # type: ignore[valid-type]
    """Learner settings: the fields of DQNConfig but ``learner`` (gamma, lr, batch_size,
    n_step, double_dqn, ...)."""
    greedy: GreedySettings = Field(default_factory=GreedySettings)  # type: ignore[valid-type]
    """The greedy policy's tie-breaks: the fields of GreedyRule (direct_q, hold_q, ...; all 0
    = the plain argmax)."""

    @field_validator("device")
    @classmethod
    def _a_torch_device(cls, value: str) -> str:
        if not is_torch_device(value):
            raise ValueError(DEVICE_WORDS)
        return value

    @field_validator("dqn", mode="before")
    @classmethod
    def _dqn_is_a_mapping(cls, value: Any) -> Any:
        if not isinstance(value, (dict, BaseModel)):
            raise ValueError("Input should be a valid dictionary")
        return value

    @field_serializer("dqn")
    def _dqn_as_written(self, dqn: BaseModel, info: FieldSerializationInfo) -> dict[str, Any]:
        """The ``dqn:`` keys that were set (the run's config.json keeps no defaults there)."""
        return dqn.model_dump(mode=info.mode, exclude_unset=True)

    @field_validator("greedy", mode="before")
    @classmethod
    def _greedy_is_a_mapping(cls, value: Any) -> Any:
        if not isinstance(value, (dict, BaseModel)):
            raise ValueError("Input should be a valid dictionary")
        return value

    def greedy_rule(self) -> GreedyRule:
        """The greedy policy's tie-breaks (``greedy:``)."""
        return GreedyRule.from_settings(self.greedy)

    def dqn_config(self) -> DQNConfig:
        """The learner's settings: ``dqn:`` as written, with ``learner``."""
        return DQNConfig(**self.dqn.model_dump(exclude_unset=True), learner=self.learner)

    @property
    def budget_steps(self) -> int | None:
        if self.steps is None and self.episodes is None:
            return DEFAULT_STEPS
        return self.steps


class _EvalBase(BaseModel):
    """How ``fleet eval`` flies a run's greedy policy (and ``fleet compare`` each of its runs)."""

    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True)

    episodes: Int = Field(200, ge=1)
    """Greedy episodes on unseen plants."""
    n_envs: Int = Field(DEFAULT_ENVS, ge=1)
    """Env copies stepped together."""
    oracle: StrictBool = True
    """Set the flights against the oracle's shortest collision-free ones (the ratios)."""
    plain_argmax: StrictBool = False
    """Fly the plain argmax, whatever tie-breaks the run has (its masks stay)."""
    tie_breaks: StrictBool = False
    """Fly the tie-break rules tuned in 2026 for single_uav on top of the argmax (TIE_BREAKS).
    Tuned for one-cell moves; a rule option given as well wins."""


EvalSettings = create_model(
    "EvalSettings",
    __base__=_EvalBase,
    __doc__=_EvalBase.__doc__ + " The tie-break options are the fields of GreedyRule.",
    **{
        name: (info.annotation, info)
        for name, info in _greedy_model("_Overrides", True, "").model_fields.items()
    },
)
#: the settings that fly a run's greedy policy, as ``fleet eval`` and ``fleet render`` offer them
POLICY_OPTIONS = ("plain_argmax", "tie_breaks", *GreedyRule.names())
#: the six tie-break rules as tuned for single_uav's one-cell moves (its ``training.greedy:``
#: until macro-moves made the plain argmax fly direct): ``fleet eval --tie-breaks``
TIE_BREAKS = GreedyRule(
    direct_q=0.16,
    hold_q=0.32,
    hold_angle_deg=45.0,
    hold_ahead_cells=0.5,
    hold_clear_cells=8.0,
    hold_side_cells=3.0,
)


def eval_rule(run_rule: GreedyRule, options: Mapping[str, Any]) -> GreedyRule:
    """The rule a command flies: the plain argmax with ``options["plain_argmax"]``, else the
    run's ``run_rule`` (:data:`TIE_BREAKS` with ``options["tie_breaks"]``) with the options of
    :data:`POLICY_OPTIONS` that were given."""
    if options.get("plain_argmax"):
        return GreedyRule()
    base = TIE_BREAKS if options.get("tie_breaks") else run_rule
    return base.with_overrides(**{k: options.get(k) for k in GreedyRule.names()})


# ---------------------------------------------------------------------- a scenario's training:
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


def _report_order(err: Mapping[str, Any]) -> tuple[bool, bool]:
    """Sort key of the errors: those of ``dqn:`` last, its unknown keys first among them."""
    inside = len(err["loc"]) > 1 and err["loc"][0] == "dqn"
    return inside, inside and err["type"] != "extra_forbidden"


def settings_errors(
    training: Any, source: str, overrides: dict[str, Any] | None = None
) -> list[ScenarioError]:
    """Every error of the settings ``fleet train`` would train with: the scenario's
    ``training:`` section (from the file ``source``) with the command line's ``overrides``.
    ``fleet scenarios validate`` prints them all; :func:`resolve_settings` raises the first."""
    if not isinstance(training, dict):
        return []  # the scenario's own schema says that training: must be a mapping
    data, cli = _merged(training, overrides or {})
    try:
        TrainSettings.model_validate(data)
    except ValidationError as exc:
        errors = [problem(e) for e in sorted(exc.errors(), key=_report_order)]
        return [
            ScenarioError(
                "command line" if key.split(".")[0] in cli else source, f"training.{key}", text
            )
            for key, text in errors
        ]
    return []


def fit_errors(scenario: Scenario, overrides: dict[str, Any] | None = None) -> list[ScenarioError]:
    """The errors of valid settings that do not fit ``scenario`` (its ``training:`` with the
    command line's ``overrides``): a teammate mask where the observation lists no teammates,
    a tie-break that needs more free cells than the rays see."""
    data, cli = _merged(scenario.training or {}, overrides or {})
    dqn = data.get("dqn") or {}
    origin = "command line" if "dqn" in cli else scenario.source
    errors = []
    radius = dqn.get("mask_teammates", DQNConfig.mask_teammates)
    if radius and min(scenario.sensing.neighbors, scenario.n_agents - 1) == 0:
        errors.append(
            ScenarioError(
                origin,
                "training.dqn.mask_teammates",
                "the observation lists no teammates (a single UAV, or "
                "sensing.neighbors 0): set it to 0",
            )
        )
    rule = GreedyRule.from_settings(data.get("greedy") or {})
    for key, text in rule_problems(rule, scenario):
        errors.append(ScenarioError(scenario.source, f"training.greedy.{key}", text))
    return errors + asynchronous_errors(scenario, data, cli)


def asynchronous_errors(
    scenario: Scenario, data: Mapping[str, Any], cli: Mapping[str, Any]
) -> list[ScenarioError]:
    """``flight.asynchronous`` learns each UAV's own macro transitions: for the shared and
    independent learners, one decision per transition (``dqn.n_step`` 1). VDN and QMIX learn a
    joint value of joint transitions, which UAVs deciding at their own times do not make."""
    if not scenario.flight.asynchronous:
        return []
    learner = data.get("learner", "shared")
    if learner in MIXER_LEARNERS:
        origin = "--learner" if "learner" in cli else scenario.source
        return [
            ScenarioError(
                origin,
                "training.learner" if origin == scenario.source else "",
                f"{learner} learns joint transitions; with flight.asynchronous (each UAV its own "
                "macro-moves) train shared or independent",
            )
        ]
    if (data.get("dqn") or {}).get("n_step", 1) != 1:
        return [
            ScenarioError(
                scenario.source,
                "training.dqn.n_step",
                "with flight.asynchronous a transition is one macro-move: set it to 1",
            )
        ]
    return []


def rule_problems(rule: GreedyRule, scenario: Scenario) -> list[tuple[str, str]]:
    """``(setting, problem)`` for each tie-break of ``rule`` that could never apply on
    ``scenario``: it needs more free cells along a ray than the rays see."""
    rays = scenario.final.sensing.ray_range
    return [
        (
            key,
            f"{cells:g} cells, but the rays see {rays} (sensing.ray_range): "
            "the tie-break could never apply",
        )
        for key in RAY_SETTINGS
        if (cells := getattr(rule, key)) > rays
    ]


def upgrade_run_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """A run's saved ``settings`` (config.json) with the greedy rule's old ``dqn:`` keys
    (:data:`LEGACY_RULE_KEYS`, runs before issue 24) moved to ``greedy:`` under their new
    names; settings without them come back as they were."""
    out = dict(settings)
    dqn = dict(out.get("dqn") or {})
    moved = {new: dqn.pop(old) for old, new in LEGACY_RULE_KEYS.items() if old in dqn}
    if moved:
        out["dqn"], out["greedy"] = dqn, {**moved, **(out.get("greedy") or {})}
    return out


def learner_keys(dqn: Mapping[str, Any]) -> dict[str, Any]:
    """A saved ``dqn`` dict (model.pt, config.json) without the greedy rule's old keys: the
    fields of ``DQNConfig``."""
    return {k: v for k, v in dqn.items() if k not in LEGACY_RULE_KEYS}


def resolve_settings(scenario: Scenario, overrides: dict[str, Any]) -> TrainSettings:
    """The scenario's ``training:`` merged with ``overrides`` (command line, not None): the
    settings ``fleet train`` trains with and ``fleet settings`` prints. The first of
    :func:`settings_errors`, :func:`fit_errors` and a device this machine lacks
    (:func:`device_problem`) is raised."""
    errors = settings_errors(scenario.training, scenario.source, overrides)
    errors = errors or fit_errors(scenario, overrides)
    if errors:
        raise errors[0]
    data, cli = _merged(scenario.training, overrides)
    settings = TrainSettings.model_validate(data)
    problem = device_problem(settings.device)
    if problem and "device" in cli:
        raise ScenarioError(f"--device {settings.device}", "", problem)
    if problem:
        raise ScenarioError(
            scenario.source, "training.device", f"{problem} (got {settings.device!r})"
        )
    return settings
