"""``InspectionEnv``: N UAVs inspect a power plant in wind, on a battery (PettingZoo parallel)."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import allocation, outcomes
from . import battery as bat
from . import kinematics as kin
from . import wind as wnd
from .collision import CollisionWorld
from .layout import Layout, generate_layout
from .masks import ActionMasker
from .navigation import GeodesicField
from .outcomes import CRASHED, EMPTY, LANDED, NO_CRASH, REACHED, TIMEOUT
from .plugins import resolve_plant
from .rewards import StepReward
from .scenario import Scenario, as_scenario
from .sensing import WIND_SCALE_KMH, ObsSlices, OccupancySensor, Sensed, head_affine, observe

if TYPE_CHECKING:
    from .render import Canvas


def _norm(v: np.ndarray) -> np.ndarray:
    """Row norms of (N, 3), faster than np.linalg.norm for small arrays."""
    return np.sqrt(np.einsum("nc,nc->n", v, v))


def _pairwise(p: np.ndarray) -> np.ndarray:
    """(M, M) distances between the rows of ``p`` (M, 3), ``inf`` on the diagonal."""
    d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=-1))
    np.fill_diagonal(d, np.inf)
    return d


@dataclass
class _Cache:
    """Values that follow from an episode's :class:`_State`, kept so that a step need not work
    them out again."""

    live: list[int] = field(default_factory=list)  # indices of the UAVs still flying
    live_rows: np.ndarray | None = None  # the same as an int array
    live_factor: np.ndarray | None = None  # (N,) 1.0 where still flying, else 0.0
    drift_gain: np.ndarray | None = None  # (N, 1) wind.drift_gain where flying, else 0.0
    drift: np.ndarray | None = None  # (N, 3) wind drift of the next step (0 once finished)
    calm: np.ndarray | None = None  # (N,) the wind's energy term of the next step
    goal_dist: np.ndarray | None = None  # (N,) straight-line distance to the goal now
    left: np.ndarray | None = None  # indices of the targets not yet inspected
    targets_left: float = 1.0  # the fraction of the targets not yet inspected (common: 1)
    reassign: bool = True  # targets.assignment matching: match again at the next sense
    spares: bool = False  # some flying UAV has no target (allocation.SPARE): it holds position
    inside: bool = True  # every UAV still acting is in the world (none left it this step)


@dataclass
class _State:
    """The mutable state of one episode (all agents at once); ``cache``: what follows from it."""

    layout: Layout
    collisions: CollisionWorld
    wind: wnd.WindState
    pos: np.ndarray  # (N, 3)
    alive: np.ndarray  # (N,) bool
    battery: np.ndarray  # (N,)
    energy: np.ndarray  # (N,) used so far
    last_offsets: np.ndarray  # (N, 3)
    inspected: np.ndarray  # (K,) bool
    inspected_by: np.ndarray  # (N,) int, targets each UAV inspected
    clearance: np.ndarray  # (N,)
    clearance_dir: np.ndarray  # (N, 3)
    wind_now: np.ndarray  # (N, 3) km/h at the current positions
    outcome: np.ndarray  # (N,) int code, see outcomes.OUTCOME_CODE (0 = still flying)
    crash: np.ndarray  # (N,) int code, index into outcomes.CRASH_KINDS (0 = none)
    goal: np.ndarray  # (N, 3) each UAV's current target
    goal_index: np.ndarray  # (N,) int, index of that target
    goal_code: np.ndarray  # (N,) int: goal_index, but -1 - i for a spare i (sensing's same-target)
    occupancy: OccupancySensor
    geodesic: GeodesicField | None  # rewards.distance: geodesic
    paths: list[list[list[float]]] = field(default_factory=list)
    t: int = 0  # physics steps (cells) flown: the step limit counts these
    cells: int = 0  # cells the last step flew (flight.macro_cells > 1: up to that many)
    landing_spots: np.ndarray | None = None  # (M, 3) clear-column cell centres, once needed
    # flight.asynchronous: the move each UAV flies and the cells left of it (0: it decides)
    flown: np.ndarray | None = None  # (N,) int action indices
    left: np.ndarray | None = None  # (N,) int
    cache: _Cache = field(default_factory=_Cache)


class InspectionEnv(ParallelEnv):
    """N UAVs fly a power plant to inspection targets (PettingZoo ``ParallelEnv``).

    **Agents** ``uav_0 … uav_{N-1}``; an agent leaves ``agents`` when its flight ends.

    **Action space** ``Discrete(27)``: move ``(a // 9 - 1, a // 3 % 3 - 1, a % 3 - 1)`` times
    ``uavs.step`` cells; action 13 hovers. The wind then drifts the UAV by
    ``wind.drift_gain × wind (km/h)`` cells. A flying agent left out of ``step``'s actions
    hovers; the actions of agents whose flight has ended are ignored. A ValueError for an action
    outside ``[0, 27)`` or a name that is no agent; a RuntimeError for ``step`` before
    ``reset`` or after the episode's end.

    **Observation space** ``Box(-1, 1, (D,), float32)`` with named slices, see
    :mod:`fleet.envs.sensing` (``env.obs_slices.slices``). D = 75 + 8k, where k =
    min(sensing.neighbors, N - 1).

    **Target allocation** (``shared`` mode) by ``targets.assignment``, see
    :mod:`fleet.envs.allocation`; :attr:`assignment` is each UAV's target now.

    **Global state** :meth:`state` in :meth:`state_space` (``Box(-1, 1, (11 N + 4 K + 4,))``),
    for centralised critics and mixers, see :meth:`state`.

    **Rewards** (the paper's Algorithm 2, constants from ``rewards:``) per step:
    ``climb_weight·|z − z_target| + target_weight·(d_prev − d)`` (× ``d0/d`` with
    ``proximity_scaling``; ``d`` straight or, with ``distance: geodesic``, around the obstacles)
    ``+ idle`` when hovering ``+ step + energy × battery used`` ``+ separation ×
    Σ_j max(0, 1 − d_j / separation_radius)`` over flying teammates; plus ``reach`` on reaching a
    target, ``crash`` on a crash, ``timeout`` at the step limit, ``battery_empty`` when the
    battery is empty. ``team: true`` gives every acting UAV the mean of their rewards. See
    :mod:`fleet.envs.rewards`.

    **Start state** a freshly generated, certified-solvable layout each episode
    (:mod:`fleet.envs.layout`); starts and targets at cell centres with clearance.

    **Episode end** per UAV: *reached* (``common`` mode: its target; ``shared`` mode: every
    target inspected by the fleet) → terminated; *crashed* (obstacle, other UAV, ground,
    leaving the world; exact FCL geometry on the swept volume) → terminated; *battery* empty →
    terminated; *timeout* at ``episode.max_steps`` → truncated. The episode ends when every
    UAV is done or every target is inspected (the rules: :mod:`fleet.envs.outcomes`).
    ``infos[agent]`` holds ``outcome`` (None while flying), ``crash`` (obstacle / uav / ground /
    out_of_bounds), ``battery`` (fraction), ``energy`` (used), ``clearance`` (cells),
    ``inspected`` (targets this UAV inspected), ``action_mask`` (int8 over the 27 actions, 1 =
    allowed: the moves its observation rules out are 0, see :mod:`fleet.envs.masks`; after
    reset and step, not in :meth:`agent_info`). Every other info value is a number or a bool, so
    TorchRL's ``PettingZooWrapper`` can carry them: ``outcome`` and ``crash`` are codes (0 =
    none; :func:`~fleet.envs.outcome_name` and :func:`~fleet.envs.crash_name` give the words)
    and ``reached``, ``crashed``, ``battery_empty``, ``timeout`` are flags.

    **Arguments** ``scenario``: a path to a YAML file or a loaded
    :class:`fleet.envs.scenario.Scenario`; ``render_mode``: None, ``"rgb_array"`` or ``"human"``;
    ``stage``: a curriculum stage to play (default: the scenario as written).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "fleet_inspection_v0",
        "render_modes": ["rgb_array", "human"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: Scenario | str | Path,
        render_mode: str | None = None,
        stage: int | None = None,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.base_scenario = as_scenario(scenario)
        self.render_mode = render_mode
        self._pending: tuple[int | None, Scenario] | None = None
        self._state: _State | None = None
        self._apply(stage, self._resolve(stage))
        n = self.scenario.n_agents
        self.possible_agents = [f"uav_{i}" for i in range(n)]
        self._names = frozenset(self.possible_agents)
        self.agents: list[str] = []
        self.obs_slices = self._masker.slices
        self._obs_space = spaces.Box(-1.0, 1.0, (self.obs_slices.dim,), dtype=np.float32)
        self._act_space = spaces.Discrete(kin.N_ACTIONS)
        self._all_rows = np.arange(n)
        stages = range(len(self.base_scenario.curriculum.stages))
        # the most targets of any stage: fewer are padded (inspected, at the world's corner)
        self._state_targets = max(
            [self.base_scenario.targets.count]
            + [self.base_scenario.at_stage(i).targets.count for i in stages]
        )
        self.state_space = spaces.Box(
            -1.0, 1.0, (11 * n + 4 * self._state_targets + 4,), dtype=np.float32
        )
        self._rng = np.random.default_rng()
        self._canvas: Canvas | None = None  # the figure of the last frame, once rendered

    # ---------------------------------------------------------------- spaces
    @functools.cache  # noqa: B019 - one env, a handful of agents: the same object every call
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    # ---------------------------------------------------------------- curriculum
    def _resolve(self, stage: int | None) -> Scenario:
        return self.base_scenario if stage is None else self.base_scenario.at_stage(stage)

    def _apply(self, stage: int | None, scn: Scenario) -> None:
        """Make ``scn`` the scenario being played, with its derived constants."""
        self._reward = StepReward(scn.rewards, scn.targets.radius, scn.uavs.step)
        self._turn_cost = bool(scn.rewards.turn)
        self._metric = kin.octile if scn.rewards.distance == "octile" else _norm
        self._reach2 = np.array(scn.targets.radius**2)  # 0-d: faster than a float in ufuncs
        self._matching = scn.targets.assignment == "matching"
        self._moves = kin.commanded_moves(np.arange(kin.N_ACTIONS), scn.uavs.step)  # (27, 3)
        self._bounds = np.asarray(scn.world.bounds, dtype=float)
        self._low, self._high = np.array(scn.uavs.radius), self._bounds - scn.uavs.radius
        self._drift_gain = np.array(scn.wind.drift_gain)  # cells of drift per km/h
        self._head_affine = head_affine(
            self._bounds, scn.battery.capacity, scn.sensing.clearance_range
        )
        self._energy = bat.EnergyModel(scn.battery, kin.ACTION_OFFSETS, scn.uavs.step)
        self._plant = resolve_plant(scn)  # the scenario's layout generator and wind model
        self._masker = ActionMasker(
            ObsSlices(min(scn.sensing.neighbors, scn.n_agents - 1)),
            scn.uavs.step,
            scn.sensing.neighbor_range,
            scn.sensing.teammate_mask_cells,
        )
        self.stage, self.scenario = stage, scn

    def set_stage(self, stage: int | None) -> None:
        """Play curriculum ``stage`` from the next ``reset`` on (same N, same spaces)."""
        staged = self._resolve(stage)
        if staged.n_agents != self.scenario.n_agents:
            raise ValueError(f"stage {stage} changes the number of UAVs")
        if self._state is None:
            self._apply(stage, staged)
        else:
            self._pending = (stage, staged)

    # ---------------------------------------------------------------- reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self._pending is not None:
            self._apply(*self._pending)
            self._pending = None
        scn, n = self.scenario, self.scenario.n_agents
        layout = generate_layout(scn, self._rng, self._plant.layout)
        wind = self._plant.wind.reset(self._rng)
        st = _State(
            layout=layout,
            collisions=CollisionWorld(layout.obstacles, n, scn.uavs.radius, layout.grid),
            wind=wind,
            pos=layout.starts.copy(),
            alive=np.ones(n, dtype=bool),
            battery=np.full(n, scn.battery.capacity),
            energy=np.zeros(n),
            last_offsets=np.zeros((n, 3)),
            inspected=np.zeros(len(layout.targets), dtype=bool),
            inspected_by=np.zeros(n, dtype=np.int64),
            clearance=np.zeros(n),
            clearance_dir=np.zeros((n, 3)),
            wind_now=np.zeros((n, 3)),
            outcome=np.zeros(n, dtype=np.int64),
            crash=np.zeros(n, dtype=np.int64),
            goal=np.zeros((n, 3)),
            goal_index=np.zeros(n, dtype=np.intp),
            goal_code=np.zeros(n, dtype=np.intp),
            occupancy=OccupancySensor(
                layout.grid,
                scn.uavs.radius,
                scn.uavs.step,
                scn.sensing.ray_range,
                scn.sensing.occupancy_margin,
            ),
            geodesic=(
                GeodesicField(layout.free, layout.targets)
                if scn.rewards.distance == "geodesic"
                else None
            ),
        )
        st.paths = [[p] for p in st.pos.tolist()]
        if self.scenario.flight.asynchronous:
            st.flown = np.full(n, kin.HOVER, dtype=np.intp)
            st.left = np.zeros(n, dtype=np.int64)
        self._set_live(st)
        self._state = st
        self.agents = list(self.possible_agents)
        self._sense()
        obs = self._observations()
        infos = self._infos(list(range(n)), self._masker(obs))
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}, infos

    # ---------------------------------------------------------------- step
    def step(self, actions: dict[str, int]):
        st = self._require_flying()
        live = st.cache.live  # who acts: replaced, never changed, when flights end
        idx = self._action_indices(actions, live)
        flight = self.scenario.flight
        if flight.asynchronous:
            return self._pack(live, self._async_cell(idx))
        reward, stop = self._landings(*self._cell(idx, flight.macro_cells > 1))
        cells = 1
        while cells < flight.macro_cells and not stop:
            more, stop = self._landings(*self._cell(idx, True))
            reward = reward + more
            cells += 1
        st.cells = cells
        return self._pack(live, reward)

    def _landings(self, reward: np.ndarray, stop: bool) -> tuple[np.ndarray, bool]:
        """``targets.spares: land``: after every cell (of a macro-move too, so that a
        macro-move is exactly its cells flown one by one), the spares whose column is clear
        land (:meth:`_land_spares`); a landing ends a flight, so the macro-move stops."""
        st = self._st
        if self.scenario.targets.spares != "land" or not st.cache.spares:
            return reward, stop
        flying = len(st.cache.live)
        reward = self._land_spares(reward)
        return reward, stop or len(st.cache.live) != flying

    def _cell(self, idx: np.ndarray, macro: bool) -> tuple[np.ndarray, bool]:
        """One physics step of one cell for every flying UAV with actions ``idx`` (N,): drift,
        battery, the FCL sweep, arrivals, flight ends, the reward terms and the sense at the new
        positions. Returns the rewards (N,) and, with ``macro``, whether a macro-move stops here
        (see :class:`fleet.envs.schema.Flight`)."""
        st, scn = self._st, self.scenario
        c = st.cache
        acting, live, rows, factor = st.alive, c.live, c.live_rows, c.live_factor
        everyone = len(live) == len(acting)
        old, goal, goal_index = st.pos, st.goal, st.goal_index
        used = self._energy(idx, st.wind_now, c.calm)
        if not everyone:
            used = used * factor  # 0 for finished UAVs
        new = kin.move(old, self._moves.take(idx, axis=0), c.drift)  # finished: no drift
        st.battery, empty = bat.drain(st.battery, used)
        st.energy = st.energy + used
        st.pos = new
        offsets = kin.ACTION_OFFSETS.take(idx, axis=0)
        turned = None  # the first move is free; no turn term: no comparison
        if self._turn_cost and st.t:
            turned = (offsets != st.last_offsets).any(axis=1)
        st.last_offsets = offsets  # finished: never observed again
        st.t += 1
        crash, c.inside = outcomes.crashes(
            old,
            new,
            acting,
            everyone,
            self._low,
            self._high,
            st.collisions,
            scn.uavs.mutual_collisions,
        )
        target_d2 = self._target_d2(new)
        d_old, d_new, d_start = self._goal_distances(old, new, goal, goal_index, target_d2)
        crowding = self._reward.crowding(new, rows)
        flying = acting if crash is None else acting & (crash == NO_CRASH)
        paid = self._arrivals(flying, target_d2, everyone and crash is None)
        ends = None  # the outcome codes of the flights that end now
        if crash is not None or paid is not None or empty.any() or st.t >= scn.episode.max_steps:
            ends = st.outcome * self._flights_end(acting, crash, empty)
        reward = self._reward(
            d_old=d_old,
            d_new=d_new,
            z=new[:, 2],
            z_goal=goal[:, 2],
            actions=idx,
            used=used,
            acting=acting,
            d_start=d_start,
            crowding=crowding,
            live_factor=None if everyone else factor,
            paid=paid or (),
            ends=ends,
            turned=turned,
        )
        self._plant.wind.step(st.wind, self._rng)
        points = new.tolist()
        for i in live:
            st.paths[i].append(points[i])
        self._sense(target_d2)
        if not macro:
            return reward, False
        if paid is not None or len(c.live) != len(live):
            return reward, True  # a point inspected or a flight ended: everyone decides again
        return reward, self._macro_stops(old, goal, offsets)

    def _async_cell(self, idx: np.ndarray) -> np.ndarray:
        """``flight.asynchronous``: one cell for every flying UAV. A UAV that decides (no cells
        left of its move) starts ``idx``'s move; the others fly theirs on. Each UAV's move then
        ends on its own events (:meth:`_own_stops`), or after ``flight.macro_cells`` cells.
        Returns the rewards (N,)."""
        st = self._st
        deciding = st.left == 0
        st.flown = np.where(deciding, idx, st.flown)
        st.left = np.where(deciding, self.scenario.flight.macro_cells, st.left)
        old, goal, goal_index = st.pos, st.goal.copy(), st.goal_index  # goal: changed in place
        inspected = st.inspected_by.copy()  # counted in place
        reward, _ = self._cell(st.flown, False)
        if self.scenario.targets.spares == "land" and st.cache.spares:
            reward = self._land_spares(reward)
        st.cells = 1
        stops = self._own_stops(old, goal, kin.ACTION_OFFSETS.take(st.flown, axis=0))
        stops |= (st.goal_index != goal_index) | (st.goal != goal).any(axis=1)
        stops |= st.inspected_by != inspected
        st.left = np.where(stops | ~st.alive, 0, st.left - 1)
        return reward

    def _own_stops(self, old: np.ndarray, goal: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(N,) bool: each flying UAV's macro-move stops after the cell it just flew from
        ``old`` towards ``goal`` along ``offsets`` (all (N, 3)), by the rules of
        :meth:`_macro_stops`, each UAV on its own events (a pair closing in stops both)."""
        st, flight = self._st, self.scenario.flight
        rows = st.cache.live_rows
        out = np.zeros(len(st.pos), dtype=bool)
        if not len(rows):
            return out
        pos, off, half = st.pos[rows], offsets[rows], 0.5 * self.scenario.uavs.step
        before = (goal[rows] - old[rows]) * off  # per axis: how far ahead the goal lay
        after = (goal[rows] - pos) * off
        stop = ((off != 0) & (before >= half) & (after < half)).any(axis=1)
        ahead = np.einsum("nc,nc->n", st.clearance_dir[rows], off) > 0
        if flight.stop_drift:  # an obstacle beside the move that the drift closes on
            ahead |= np.einsum("nc,nc->n", st.clearance_dir[rows], pos - old[rows]) > 0
        stop |= ahead & (st.clearance[rows] < flight.stop_clearance)
        room = np.where(off > 0, self._high - pos, np.where(off < 0, pos - self._low, np.inf))
        stop |= (room < flight.stop_clearance).any(axis=1)
        if len(rows) > 1 and flight.stop_separation and self.scenario.uavs.mutual_collisions:
            gap_new, gap_old = _pairwise(pos), _pairwise(old[rows])
            stop |= ((gap_new < flight.stop_separation) & (gap_new < gap_old)).any(axis=1)
        out[rows] = stop
        return out

    def _macro_stops(self, old: np.ndarray, goal: np.ndarray, offsets: np.ndarray) -> bool:
        """Whether a macro-move stops after the cell just flown from ``old`` towards ``goal``
        (both (N, 3)) along ``offsets`` (N, 3), for the whole fleet: some UAV came level with
        its goal on an axis it was closing (one more cell would overshoot), came within
        ``flight.stop_clearance`` of an obstacle, the ground or the world's edge it flies
        towards (``flight.stop_drift``: or of an obstacle its drifted cell closed on), or two
        came within ``flight.stop_separation`` of each other, closing (with
        ``uavs.mutual_collisions`` only): :meth:`_own_stops` of any UAV."""
        return bool(self._own_stops(old, goal, offsets).any())

    def _land_spares(self, reward: np.ndarray) -> np.ndarray:
        """``targets.spares: land``: every flying spare whose descent is clear lands (the
        capsule its sphere sweeps straight down to the ground, FCL against every obstacle). Its
        flight ends with the outcome ``landed``, charged ``battery.descend`` per cell of its
        height above the ground. A spare above a structure flies on to the nearest spot whose
        column is clear (:meth:`_divert`) and lands once the column below it is clear; with no
        such spot its flight ends as a ``landing`` crash (``rewards.crash``, added to
        ``reward`` (N,), which is returned)."""
        st, scn = self._st, self.scenario
        landing = st.alive & (st.goal_index == allocation.SPARE)
        if not landing.any():
            return reward
        rows = landing.nonzero()[0]
        clear = st.collisions.descents_clear(st.pos[rows], scn.uavs.radius)
        flying = int(st.alive.sum())
        if not clear.all():
            landing[rows[~clear]] = False
            reward = self._divert(rows[~clear], reward)
        if landing.any():
            height = np.maximum(st.pos[:, 2] - scn.uavs.radius, 0.0) / scn.uavs.step
            used = np.where(landing, height * scn.battery.descend, 0.0)
            st.battery = np.maximum(st.battery - used, 0.0)
            st.energy = st.energy + used
            st.outcome[landing] = LANDED
            st.alive = st.alive & ~landing
        if int(st.alive.sum()) != flying:  # a spare landed or crashed: who flies changed
            self._set_live(st)
        return reward

    def _divert(self, rows: np.ndarray, reward: np.ndarray) -> np.ndarray:
        """The spares ``rows`` cannot come down where they are: each flies to the nearest
        centre of a cell whose column is clear down to the ground (:meth:`_landing_spots`).
        Those without one crash (``landing``); ``reward`` (N,) with their crash penalty."""
        st = self._st
        spots = self._landing_spots()
        if not len(spots):
            st.outcome[rows] = CRASHED
            st.crash[rows] = outcomes.CRASH_CODE["landing"]
            st.alive[rows] = False
            reward = reward.copy()
            reward[rows] += self.scenario.rewards.crash
            return reward
        here = st.pos[rows]
        d2 = ((here[:, None, :] - spots[None, :, :]) ** 2).sum(axis=-1)
        st.goal[rows] = spots[d2.argmin(axis=1)]
        st.cache.goal_dist = _norm(st.goal - st.pos)
        return reward

    def _landing_spots(self) -> np.ndarray:
        """(M, 3) centres of the cells a spare can land from: every cell of its column, from it
        down to the ground, keeps the UAV's sphere clear (clearance ≥ radius + 1/2, so the
        descent between their centres is clear), in the starts' connected free space."""
        st = self._st
        if st.landing_spots is None:
            layout = st.layout
            clear = layout.grid.dist >= self.scenario.uavs.radius + 0.5
            column = np.logical_and.accumulate(clear, axis=2) & layout.free
            home = tuple(np.floor(layout.starts[0]).astype(int))
            column &= layout.component == layout.component[home]
            st.landing_spots = np.argwhere(column) + 0.5
        return st.landing_spots

    def _action_indices(self, actions: dict[str, int], live: list[int]) -> np.ndarray:
        """(N,) action of each acting UAV (hover for missing ones). The actions of UAVs whose
        flight has ended are ignored (TorchRL's PettingZooWrapper sends one for every agent at
        every step); a name that is no agent of this env is a ValueError."""
        if not actions.keys() <= self._names:
            unknown = [a for a in actions if a not in self._names]
            raise ValueError(
                f"actions for {unknown!r}, which are not agents of this env (its "
                f"agents: {self.possible_agents[0]} … {self.possible_agents[-1]})"
            )
        names = self.possible_agents
        chosen = [kin.HOVER] * len(names)
        for i in live:
            a = actions.get(names[i], kin.HOVER)
            if not 0 <= a < kin.N_ACTIONS:
                raise ValueError(f"{names[i]}: action {a} is not in [0, {kin.N_ACTIONS})")
            chosen[i] = a
        return np.array(chosen, dtype=np.int64)

    def _require_state(self) -> _State:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        return self._state

    def _require_flying(self) -> _State:
        st = self._require_state()
        if not st.cache.live:
            raise RuntimeError("the episode is over (every flight has ended): call reset()")
        return st

    @property
    def _st(self) -> _State:
        """The episode's state, inside a step or a reset (where it always exists)."""
        return self._state  # type: ignore[return-value]

    def _target_d2(self, points: np.ndarray) -> np.ndarray:
        """(N, K) squared distances from ``points`` (N, 3) to the episode's targets."""
        diff = points[:, None, :] - self._st.layout.targets[None]
        return np.einsum("nkc,nkc->nk", diff, diff)

    def _distances(
        self, points: np.ndarray, goal: np.ndarray, goal_index: np.ndarray
    ) -> np.ndarray:
        """(N,) distance from each of ``points`` to its goal, as ``rewards.distance`` says."""
        field = self._st.geodesic
        if field is None:
            return self._metric(goal - points)
        if self._st.cache.spares:  # a spare's goal is its hold point, not a target: straight line
            out, aimed = _norm(goal - points), goal_index != allocation.SPARE
            out[aimed] = field(points[aimed], goal_index[aimed])
            return out
        return field(points, goal_index)  # unit-cell moves: cells, like the straight line

    def _goal_distances(
        self,
        old: np.ndarray,
        new: np.ndarray,
        goal: np.ndarray,
        goal_index: np.ndarray,
        target_d2: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(N,) distances to the goal before and after the step, and from the start (None
        without ``proximity_scaling``), as ``rewards.distance`` measures them; ``target_d2``
        (N, K): squared distances from ``new`` to the targets."""
        st = self._st
        if st.geodesic is None and self._metric is _norm:  # |goal - old| known from the sense
            d_old = st.cache.goal_dist
            d_new = (
                _norm(goal - new)
                if st.cache.spares
                else np.sqrt(target_d2[self._all_rows, goal_index])
            )
        else:
            d_old = self._distances(old, goal, goal_index)
            d_new = self._distances(new, goal, goal_index)
        d_start = None
        if self.scenario.rewards.proximity_scaling:
            d_start = self._distances(st.layout.starts, goal, goal_index)
        return d_old, d_new, d_start

    def _arrivals(
        self, flying: np.ndarray, target_d2: np.ndarray, all_fly: bool
    ) -> list[int] | None:
        """:func:`fleet.envs.outcomes.arrivals` on the episode (who is paid for each target
        reached; None: no flying UAV is within reach of any); in ``shared`` mode the caches of
        the targets left are renewed."""
        st = self._st
        common = self.scenario.targets.mode == "common"
        paid = outcomes.arrivals(
            target_d2,
            self._reach2,
            flying,
            all_fly,
            common,
            st.inspected,
            st.inspected_by,
            st.outcome,
        )
        if paid is not None and not common:
            c = st.cache
            c.left = None  # recomputed at the next sense
            c.reassign = True
            c.targets_left = 1.0 - np.count_nonzero(st.inspected) / len(st.inspected)
        return paid

    def _flights_end(
        self, acting: np.ndarray, crash: np.ndarray | None, empty: np.ndarray
    ) -> np.ndarray:
        """:func:`fleet.envs.outcomes.flights_end` on the episode: (N,) bool of the UAVs whose
        flight ended this step; who flies is updated."""
        st, scn = self._st, self.scenario
        if crash is None:
            crash = np.zeros(len(acting), dtype=np.int64)
        all_inspected = scn.targets.mode == "shared" and st.inspected.all()
        ended = outcomes.flights_end(
            st.outcome, st.crash, acting, crash, empty, all_inspected, st.t >= scn.episode.max_steps
        )
        st.alive = acting & ~ended
        self._set_live(st)
        if not st.cache.reassign and (st.goal_index[ended] != allocation.SPARE).any():
            st.cache.reassign = True  # a point is free again (a spare's end frees none)
        return ended

    def _set_live(self, st: _State) -> None:
        """Who still flies, in the forms the step uses (``st.alive`` is set)."""
        c = st.cache
        c.live_rows = st.alive.nonzero()[0]
        c.live = c.live_rows.tolist()
        c.live_factor = st.alive.astype(float)
        c.drift_gain = self._drift_gain * c.live_factor[:, None]

    # ---------------------------------------------------------------- sensing
    def _sense(self, target_d2: np.ndarray | None = None) -> None:
        """Wind, clearance and current goal at the new positions (used by obs and next step);
        ``target_d2``: squared distances (N, K) to the targets there, when already known."""
        st, scn = self._st, self.scenario
        c = st.cache
        st.wind_now = wind = self._plant.wind(st.pos, st.t, st.wind)
        c.drift = wnd.drift(wind, c.drift_gain)  # 0 once finished
        c.calm = self._energy.calm(wind)
        st.clearance, st.clearance_dir = st.collisions.clearance(
            st.pos, st.alive, scn.sensing.clearance_range, live=c.live
        )
        if target_d2 is None:
            target_d2 = self._target_d2(st.pos)
        self._choose_targets(target_d2)
        c.goal_dist = (
            _norm(st.goal - st.pos)
            if c.spares
            else np.sqrt(target_d2[self._all_rows, st.goal_index])
        )

    def _choose_targets(self, target_d2: np.ndarray) -> None:
        """Set each UAV's current target (``goal``, ``goal_index``) by ``targets.assignment``
        among those not yet inspected; ``target_d2`` (N, K): squared distances to the targets."""
        st = self._st
        c, targets = st.cache, st.layout.targets
        if len(targets) == 1:
            if st.t == 0:
                st.goal = np.repeat(targets, len(st.pos), axis=0)
            return
        if c.left is None:
            left = (~st.inspected).nonzero()[0]
            c.left = left if len(left) else np.arange(len(targets))
        if not self._matching:
            st.goal_index = st.goal_code = allocation.nearest(target_d2, c.left)
        elif c.reassign:
            before = st.goal_index
            st.goal_index = allocation.matching(target_d2, c.left, st.alive, before)
            c.reassign = False
            spare = st.goal_index == allocation.SPARE
            c.spares = bool(spare.any())
            st.goal_code = st.goal_index
            if c.spares:  # a spare holds: where it is, or where it already held
                st.goal_code = np.where(spare, -1 - self._all_rows, st.goal_index)
                held = spare & (before == allocation.SPARE)
                goal = targets.take(np.maximum(st.goal_index, 0), axis=0)
                goal[spare] = st.pos[spare]
                goal[held] = st.goal[held]
                st.goal = goal
                return
        else:
            return  # the matching holds until a point is inspected or a flight ends
        st.goal = targets.take(st.goal_index, axis=0)

    def _observations(self, rows: list[int] | None = None) -> np.ndarray:
        """Observations (len(rows), D) of the UAVs ``rows`` (default: all, in order)."""
        st, scn = self._st, self.scenario
        c = st.cache
        everyone = rows is None or len(rows) == len(st.pos)
        delta = st.goal - st.pos
        # the raw values of the slices position … clearance_direction, every UAV at once
        head = np.concatenate(
            (
                st.pos,
                st.last_offsets,
                delta,
                delta,
                c.goal_dist[:, None],
                st.battery[:, None],
                st.wind_now,
                st.clearance[:, None],
                st.clearance_dir,
            ),
            axis=1,
        )
        at = self._all_rows if everyone else np.asarray(rows)
        sensed = Sensed(
            head=head if everyone else head.take(at, axis=0),
            positions=st.pos if everyone else st.pos.take(at, axis=0),
            inside=c.inside,
            # common mode: the one target stays to be reached by every UAV still flying
            targets_left=c.targets_left,
            time_frac=min(st.t / scn.episode.max_steps, 1.0),
            fleet=st.pos,
            fleet_alive=st.alive,
            fleet_moves=st.last_offsets,
            fleet_goals=st.goal_code,
            rows=at,
        )
        return observe(
            sensed, self.obs_slices, st.occupancy, self._head_affine, scn.sensing.neighbor_range
        )

    def _infos(
        self, which: list[int], masks: np.ndarray | None = None
    ) -> dict[str, dict[str, Any]]:
        """The info dicts of the UAVs ``which``; with ``masks`` (a row per UAV of ``which``:
        its action mask, :mod:`fleet.envs.masks`) each also holds its ``action_mask``."""
        st = self._st
        battery = (st.battery / self.scenario.battery.capacity).tolist()
        energy, clearance = st.energy.tolist(), st.clearance.tolist()
        outcome, crash, inspected = st.outcome.tolist(), st.crash.tolist(), st.inspected_by.tolist()
        reached, crashed, empty, timeout, landed = REACHED, CRASHED, EMPTY, TIMEOUT, LANDED
        decides = [True] * len(st.pos) if st.left is None else (st.left == 0).tolist()
        out = {
            self.possible_agents[i]: {
                "outcome": outcome[i],
                "crash": crash[i],
                "reached": outcome[i] == reached,
                "crashed": outcome[i] == crashed,
                "battery_empty": outcome[i] == empty,
                "timeout": outcome[i] == timeout,
                "landed": outcome[i] == landed,
                "battery": battery[i],
                "energy": energy[i],
                "clearance": clearance[i],
                "inspected": inspected[i],
                "step": st.t,
                "cells": st.cells,
                "decides": decides[i],
            }
            for i in which
        }
        if masks is not None:
            for j, i in enumerate(which):
                out[self.possible_agents[i]]["action_mask"] = masks[j]
        return out

    def _pack(self, rows: list[int], reward: np.ndarray):
        st = self._st
        obs = self._observations(rows)
        names = self.possible_agents
        rew, out = reward.tolist(), st.outcome.tolist()
        keys = [names[i] for i in rows]
        terminated, truncated = outcomes.terminated, outcomes.truncated
        result = (
            dict(zip(keys, obs, strict=True)),
            {a: rew[i] for a, i in zip(keys, rows, strict=True)},
            {a: terminated(out[i]) for a, i in zip(keys, rows, strict=True)},
            {a: truncated(out[i]) for a, i in zip(keys, rows, strict=True)},
            self._infos(rows, self._masker(obs)),
        )
        live = st.cache.live
        if len(self.agents) != len(live):
            self.agents = [names[i] for i in live]
        return result

    # ---------------------------------------------------------------- views
    def agent_info(self, agent: str) -> dict[str, Any]:
        """The info dict of ``agent`` now (also after its flight ended)."""
        if agent not in self.possible_agents:
            raise KeyError(agent)
        return self._infos([self.possible_agents.index(agent)])[agent]

    @property
    def rng_state(self) -> dict[str, Any]:
        """State of the env's random generator (layouts, wind); settable, to replay episodes."""
        return self._rng.bit_generator.state

    @rng_state.setter
    def rng_state(self, state: dict[str, Any]) -> None:
        self._rng.bit_generator.state = state

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) current UAV positions (a copy)."""
        return self._require_state().pos.copy()

    @property
    def asynchronous(self) -> bool:
        """``flight.asynchronous``: each UAV flies its own macro-moves (see :meth:`flown`)."""
        return self.scenario.flight.asynchronous

    def flown(self, actions: list[int]) -> list[int]:
        """The actions the UAVs (rows of ``actions``, one per possible agent) will fly at the
        next step: their own where they decide, the move they fly on where not
        (``flight.asynchronous``; otherwise ``actions`` as given)."""
        st = self._require_state()
        if st.left is None:
            return actions
        return np.where(st.left == 0, np.asarray(actions), st.flown).tolist()

    @property
    def targets(self) -> np.ndarray:
        """(K, 3) target positions of this episode (a copy)."""
        return self._require_state().layout.targets.copy()

    @property
    def inspected(self) -> np.ndarray:
        return self._require_state().inspected.copy()

    @property
    def assignment(self) -> np.ndarray:
        """(N,) int: the index of the target each UAV flies to now (common mode: all 0;
        ``-1``, :data:`fleet.envs.allocation.SPARE`: no point is left for it, it holds)."""
        return self._require_state().goal_index.copy()

    def state(self) -> np.ndarray:
        """The global state (PettingZoo's ``state()``), float32 in :attr:`state_space`.

        In order, each normalised to [-1, 1]: per UAV (N rows each) position ``2 p / bounds -
        1`` (3), last commanded move (3), offset to its assigned target ``/ bounds`` (3),
        battery fraction (1), flying flag (1); per target (K) position ``2 p / bounds - 1``
        (3) and inspected flag (1) (a stage with fewer targets than the most of any stage pads
        with inspected targets at the corner ``-1``); the base wind ``/ 60 km/h`` (3,
        clipped) and the fraction of the step limit used (1).
        """
        st, scn = self._require_state(), self.scenario
        b = self._bounds
        pad = self._state_targets - len(st.layout.targets)
        if pad < 0:
            raise RuntimeError(
                f"state(): {len(st.layout.targets)} targets, the state space "
                f"holds {self._state_targets}"
            )
        targets = np.pad(
            2.0 * st.layout.targets / b - 1.0, ((0, pad), (0, 0)), constant_values=-1.0
        )
        parts = (
            (2.0 * st.pos / b - 1.0).ravel(),
            st.last_offsets.ravel(),
            ((st.goal - st.pos) / b).ravel(),
            st.battery / scn.battery.capacity,
            st.alive.astype(float),
            targets.ravel(),
            np.pad(st.inspected.astype(float), (0, pad), constant_values=1.0),
            np.asarray(st.wind.base, dtype=float) / WIND_SCALE_KMH,
            [min(st.t / scn.episode.max_steps, 1.0)],
        )
        return np.clip(np.concatenate(parts), -1.0, 1.0).astype(np.float32)

    @property
    def layout(self) -> Layout:
        return self._require_state().layout

    def paths(self) -> list[np.ndarray]:
        """Each UAV's positions so far, (T_i, 3) arrays."""
        return [np.array(p) for p in self._require_state().paths]

    def scene(self) -> dict[str, Any]:
        """The current episode as a plain JSON-ready dict (shapes as in trajectory export)."""
        st, scn = self._require_state(), self.scenario
        return {
            "scenario": scn.name,
            "bounds": [float(b) for b in scn.world.bounds],
            "obstacles": [o.to_dict() for o in st.layout.obstacles],
            "targets": [
                {"position": [float(v) for v in p], "inspected": bool(done)}
                for p, done in zip(st.layout.targets, st.inspected, strict=True)
            ],
            "target_radius": float(scn.targets.radius),
            "target_mode": scn.targets.mode,
            "assignment": scn.targets.assignment if scn.targets.mode == "shared" else None,
            "uavs": {
                "radius": float(scn.uavs.radius),
                "starts": st.layout.starts.tolist(),
                "positions": st.pos.tolist(),
                "alive": st.alive.tolist(),
                "assigned": st.goal_index.tolist(),
            },
            "wind_kmh": st.wind.base.tolist(),
            "step": st.t,
        }

    def render(self):
        if self.render_mode is None:
            return None
        from .render import Canvas, render_env

        if self._canvas is None:
            self._canvas = Canvas()
        return render_env(self, self.render_mode, self._canvas)

    def close(self) -> None:
        if self._canvas is not None:
            self._canvas.close()
