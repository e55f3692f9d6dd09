"""A person-like simulated user: five minutes of practice, then a table and a rule, with no simulator model.

The simulated human (:mod:`ula.human`) is a planner: at every decision it simulates every held input with the
physics from the exact state. The paper's participants had five minutes of practice, no simulator and no search.
This user has what they had:

* **Practice** (:meth:`PersonLikeUser.practice`, ``practice_s`` of simulated time, 5 minutes by default): resets of
  its own (the task's evaluation starts on placements of :data:`PRACTICE_SEED`, robot at home), on each of which it
  holds the inputs of :func:`ula.usability.inputs` (1-D +1, -1, +0.5, -0.5; 2-D the four directions and their
  halves), one after another for ``hold_s`` each, in a seeded order, and watches the task's variable: the first
  ``latent_dim`` entries of the state error (``layout.error_slice``), as :mod:`ula.usability` judges them (there,
  Pouring's is the cup's tilt; here it is the lip height, the error's first entry, in which the goal is given).
* **What it learns** (:class:`Practice`, :func:`learn`; a table, JSON-serialisable): per region of the variable
  (1-D: the bins of the task's coverage edges; 2-D: one region) the mean change of the variable per control step
  under each input, counted from the moment the input first moved it (a hold that never moved it counts as standing
  still throughout), so that an input that moves the object only sometimes ranks below one that always does; per
  input how fast the variable goes when it goes, and the reach time (control steps from pushing it at a practice
  reset until the variable moves: the hand has to get to the object first); the share of holds that moved anything.
* **Trial** (:func:`decide`, a pure function of the current value, the goal, the table and the user's state): within
  ``tolerance`` of the goal it lets go (and stays released until the error grows past ``resume`` tolerances); else it
  pushes the input whose learned rate in the current region brings the variable toward the goal fastest (where none
  does, the least bad: it tries something); a full deflection becomes its half where the input's speed times the
  user's lag (reaction time plus decision period) would carry the variable past the goal; when the error changes
  sign (an overshoot) it picks afresh, so it reverses; it gives up an input, and tries the next best one, when,
  once the input has reached the stick, it has brought the variable no closer for the input's reach time plus
  ``patience_s``, or has taken it away from the goal by more than the tolerance. It never looks ahead and never
  calls the simulator.
* **Hands** (:class:`_Hand`): the limits of the simulated study participants (:mod:`ula.study.participants`, read
  from their population, not copied): a decision every ``replan_steps`` control steps, held in between; each
  decision reaches the stick ``reaction_steps`` late; Gaussian noise on each stick axis while the stick is pushed;
  the stick's radial deadband (:class:`ula.teleop.devices.StickConfig`). A 1-D latent is the stick's vertical axis,
  as in ``ula teleop``. By default the person has the median participant's limits (``participant="median"``).

:func:`run_episode` drives one episode and returns what :func:`ula.human.run_episode` returns, so a caller can swap
it in. Everything is deterministic given the seeds. Results: docs/usability.md, "Person-like user"
(``benchmarks/person_user.py``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from pydantic import Field

from ula import envs, seeds
from ula.envs import EPISODE_STEPS, PandaTaskEnv
from ula.errors import ArtifactError, ConfigError
from ula.evaluate import placements
from ula.latent import DecoderFile
from ula.settings import NonNegativeFloat, Positive, PositiveFloat, Seed, settings
from ula.teleop.devices import StickConfig, apply_stick
from ula.usability import error_entries
from ula.usability import inputs as held_inputs

if TYPE_CHECKING:
    from ula.study.participants import Participant

PRACTICE_SEED = seeds.PRACTICE_PLACEMENTS
"""Placement seed of the practice resets (:mod:`ula.seeds`); practice reset i seeds its env with this + i."""

FORMAT = "ula-person-practice"
"""The ``format`` entry of a :class:`Practice` written as JSON."""


@settings
class PersonConfig:
    """Settings of the person-like user (the module docstring says what each does)."""

    practice_s: Annotated[float, Field(gt=0, le=3600)] = 300.0
    """Simulated time of practice, s (the paper's 5 minutes: 3,000 control steps at 10 Hz)."""
    hold_s: Annotated[float, Field(gt=0, le=10.0)] = 2.5
    """How long each practice input is held, s (a whole number of control steps, at most an episode)."""
    patience_s: NonNegativeFloat = 2.0
    """How long past an input's reach time (counted once the input has reached the stick) the user waits for it to
    bring the variable closer before trying the next best input, s."""
    tolerance: Annotated[float, Field(gt=0, lt=0.5)] = 0.03
    """Distance from the goal, as a fraction of the variable's range (its coverage edges), at which the user lets go
    (Opening: 0.75 cm)."""
    resume: Annotated[float, Field(ge=1)] = 2.0
    """Once let go at the goal, the user takes the stick up again only beyond this many tolerances (a person does not
    fiddle with what is close enough)."""
    participant: str = "median"
    """Whose limits (reaction, decision period, stick noise) the user has: a participant of the default simulated
    study's population (``ula.study.participants.population`` with ``SimulatedStudy()``'s size and seed: "P01"..),
    or "median", each limit's median over that population (control steps rounded up)."""
    reaction_s: NonNegativeFloat | None = None
    """Reaction time, s, instead of the participant's (None: the participant's)."""
    replan_s: PositiveFloat | None = None
    """Time between decisions, s, instead of the participant's (None: the participant's)."""
    noise: NonNegativeFloat | None = None
    """Standard deviation of the stick noise per axis (full deflection 1), instead of the participant's."""
    stick: StickConfig = field(default_factory=StickConfig)
    """The stick's deadband and scaling (the study's and ``ula teleop``'s default)."""
    half: Annotated[float, Field(gt=0, lt=1)] = 0.5
    """The half deflection, as a fraction of full."""
    dead_zone: Annotated[float, Field(gt=0, lt=1)] = 0.01
    """Changes of the variable up to this fraction of its range are no motion and no progress (as in
    :mod:`ula.usability`)."""
    min_samples: Positive = 5
    """Least control steps of an input in a region for the table to trust that region's rate; otherwise the input's
    rate over every region is used."""
    practice_seed: Seed = PRACTICE_SEED
    """Seed of the practice placements (:data:`PRACTICE_SEED`)."""
    seed: Seed = 0
    """Seed of the user's own randomness: the order of the practice inputs and the stick noise."""


# ----- the participant's limits -----

@dataclass(frozen=True)
class Limits:
    """A person's limits, in control steps: what :class:`_Hand` and the rule need."""

    reaction_steps: int
    replan_steps: int
    noise: float


@functools.cache
def study_participant(name: str) -> Participant:
    """A participant of the default simulated study's population, or ("median") each limit's median over it.
    (The study is imported here, not with this module: ``ula.config`` imports this module, and the study's stack,
    teleoperation included, has no place in every command's start-up.)"""
    from ula.study.participants import Participant, population
    from ula.study.simulate import SimulatedStudy

    study = SimulatedStudy()
    people = population(study.design.participants, study.seed)
    if name == "median":
        def steps(key: str) -> int:
            return math.ceil(float(np.median([getattr(p, key) for p in people])))

        def value(key: str) -> float:
            return float(np.median([getattr(p, key) for p in people]))

        return Participant("median", reaction_steps=steps("reaction_steps"), replan_steps=steps("replan_steps"),
                           noise=value("noise"), gain=value("gain"), ease=value("ease"),
                           switch_steps=steps("switch_steps"))
    for p in people:
        if p.pid == name:
            return p
    raise ConfigError(f"PersonConfig.participant: one of median, {', '.join(p.pid for p in people)}; got {name!r}")


def _steps(seconds: float, dt: float, what: str, least: int) -> int:
    steps = round(seconds / dt)
    if steps < least or abs(steps * dt - seconds) > 1e-9:
        raise ConfigError(f"PersonConfig.{what}: must be a whole number of control steps of {dt} s "
                          f"(at least {least}), got {seconds}")
    return steps


def limits(config: PersonConfig, control_dt: float) -> Limits:
    """The user's reaction, decision period and stick noise: the participant's, unless the config sets them."""
    p = study_participant(config.participant)
    reaction = p.reaction_steps if config.reaction_s is None else _steps(config.reaction_s, control_dt,
                                                                         "reaction_s", 0)
    replan = p.replan_steps if config.replan_s is None else _steps(config.replan_s, control_dt, "replan_s", 1)
    return Limits(reaction, replan, p.noise if config.noise is None else config.noise)


# ----- what practice leaves: the table -----

@dataclass(frozen=True)
class HoldRecord:
    """One practice hold: which input, the variable through it ((T + 1, k): from the hold's first step on), and
    whether it was the first hold after a reset (the hand starting from home)."""

    input: int
    x: np.ndarray
    first: bool


@dataclass
class Practice:
    """What the user learned in practice: per region of the variable and per input, the mean change per control
    step; per input its speed when moving, its reach time and how often it moved anything. Plain lists, so it is
    written and read as JSON (:meth:`to_dict`)."""

    inputs: list[list[float]]
    """The practised inputs (K, d): the full deflections, then the same halved (:func:`ula.usability.inputs`)."""
    edges: list[float] | None
    """Edges of the regions over the variable's first entry (None: one region)."""
    span: float
    """The variable's range (coverage edges), what the tolerance and the dead zone are fractions of."""
    dead: float
    """Changes up to this are no motion (the variable's unit)."""
    hold_steps: int
    """Control steps of each practice hold."""
    rate: list[list[list[float] | None]]
    """[region][input]: mean change of the variable per control step once the input moved it (None: fewer than
    ``min_samples`` steps there)."""
    samples: list[list[int]]
    """[region][input]: control steps the rate is the mean of."""
    overall: list[list[float] | None]
    """[input]: the mean change per control step over every region (None: never held)."""
    speed: list[float]
    """[input]: mean distance the variable moves per control step over the steps in which it moves (more than a
    tenth of the dead zone): how fast it goes when it goes, what the user expects to overshoot by."""
    reach_steps: list[float | None]
    """[input]: median control steps from pushing the input until the variable moved, over the holds that moved it
    from a reset (else over any hold that moved it; None: it never moved anything)."""
    moved: list[float]
    """[input]: share of its holds in which the variable moved."""
    holds: list[int]
    """[input]: holds practised."""
    min_samples: int = 1
    """Least control steps behind a region's rate."""
    env: str = ""
    """The environment practised on."""
    steps: int = 0
    """Control steps practised."""
    resets: int = 0
    """Practice resets used."""
    placement_seed: int = PRACTICE_SEED
    """Seed of the practice placements."""

    @property
    def latent_dim(self) -> int:
        return len(self.inputs[0])

    @property
    def directions(self) -> int:
        """Number of full-deflection inputs (the first half of :attr:`inputs`); input i + directions is i halved."""
        return len(self.inputs) // 2

    def region(self, x: np.ndarray) -> int:
        """The region of value ``x`` (outside the edges: the nearest end region)."""
        if self.edges is None:
            return 0
        inner = np.asarray(self.edges[1:-1])
        return int(np.searchsorted(inner, float(np.atleast_1d(x)[0]), side="right"))

    def rates(self, x: np.ndarray) -> np.ndarray:
        """(K, k): what each input does per control step where the variable is ``x``, by the region's rate where it
        has enough samples, else the input's overall rate (zero if it was never held)."""
        row = self.rate[self.region(x)]
        k = self.latent_dim
        return np.array([row[i] if row[i] is not None else (self.overall[i] or [0.0] * k)
                         for i in range(len(self.inputs))], dtype=np.float64)

    def reach(self, i: int) -> float:
        """Reach time of input ``i``, control steps; one whole hold where it never moved anything (practice waited
        that long and saw nothing)."""
        r = self.reach_steps[i]
        return float(self.hold_steps) if r is None else float(r)

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, **dataclasses.asdict(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Practice:
        """The table of :meth:`to_dict`'s dict; :class:`ArtifactError` for one of another kind."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise ArtifactError(f"not a person-like user's practice table (format {FORMAT!r}): {str(d)[:80]}")
        names = {f.name for f in dataclasses.fields(cls)}
        try:
            return cls(**{k: v for k, v in d.items() if k in names})
        except TypeError as exc:
            raise ArtifactError(f"practice table is missing fields ({exc})") from None


def learn(records: list[HoldRecord], inputs: np.ndarray, edges: list[float] | None, span: float, dead: float,
          min_samples: int = 1) -> Practice:
    """The table from practice holds (see the module docstring): a function of the records alone, so it is checked
    on synthetic ones.

    Args:
        records: the holds, any order.
        inputs: (K, d) the inputs the records' ``input`` indexes.
        edges: region edges over the variable's first entry, or None for one region.
        span: the variable's range.
        dead: changes up to this are no motion.
        min_samples: least control steps of an input in a region for its rate there.
    """
    inputs = np.asarray(inputs, dtype=np.float64)
    n_in = len(inputs)
    k = inputs.shape[1]  # the variable has as many entries as the latent
    regions = 1 if edges is None else len(edges) - 1
    table = Practice(inputs=inputs.tolist(), edges=None if edges is None else [float(e) for e in edges],
                     span=float(span), dead=float(dead), hold_steps=0, rate=[], samples=[], overall=[], speed=[],
                     reach_steps=[], moved=[], holds=[], min_samples=min_samples)
    sums = np.zeros((regions, n_in, k))
    counts = np.zeros((regions, n_in), dtype=int)
    first_reach: list[list[int]] = [[] for _ in range(n_in)]
    any_reach: list[list[int]] = [[] for _ in range(n_in)]
    moved = np.zeros(n_in, dtype=int)
    held = np.zeros(n_in, dtype=int)
    going = np.zeros(n_in)
    going_steps = np.zeros(n_in, dtype=int)
    for r in records:
        x = np.asarray(r.x, dtype=np.float64).reshape(len(r.x), -1)
        steps = len(x) - 1
        table.hold_steps = max(table.hold_steps, steps)
        held[r.input] += 1
        away = np.linalg.norm(x[1:] - x[0], axis=1) > dead
        start = 0
        if away.any():
            onset = int(np.argmax(away)) + 1  # the first step after which the variable is away from where it was
            moved[r.input] += 1
            any_reach[r.input].append(onset)
            if r.first:
                first_reach[r.input].append(onset)
            start = onset - 1
        for s in range(start, steps):
            b = table.region(x[s])
            change = x[s + 1] - x[s]
            sums[b, r.input] += change
            counts[b, r.input] += 1
            size = float(np.linalg.norm(change))
            if size > dead / 10:
                going[r.input] += size
                going_steps[r.input] += 1
    table.rate = [[(sums[b, i] / counts[b, i]).tolist() if counts[b, i] >= min_samples else None
                   for i in range(n_in)] for b in range(regions)]
    table.samples = counts.tolist()
    total = counts.sum(axis=0)
    table.overall = [(sums[:, i].sum(axis=0) / total[i]).tolist() if total[i] else None for i in range(n_in)]
    table.speed = [float(going[i] / going_steps[i]) if going_steps[i] else 0.0 for i in range(n_in)]
    table.reach_steps = [float(np.median(first_reach[i])) if first_reach[i] else
                         float(np.median(any_reach[i])) if any_reach[i] else None for i in range(n_in)]
    table.moved = [float(moved[i] / held[i]) if held[i] else 0.0 for i in range(n_in)]
    table.holds = held.tolist()
    return table


# ----- the decision rule -----

@dataclass(frozen=True)
class Rule:
    """The user's constants in the variable's units and control steps (:meth:`PersonLikeUser.make_rule`)."""

    tolerance: float
    """Lets go within this distance of the goal."""
    resume: float
    """Once let go, pushes again only beyond this distance."""
    progress: float
    """Least approach to the goal that counts as progress."""
    lag_steps: int
    """Reaction time plus decision period: how long an input carries the variable on before a correction acts, and
    how long after a choice the variable still moves under the input before it."""
    patience_steps: int
    """Waited past an input's reach time (once the input has reached the stick) before trying the next."""
    period: int
    """Control steps between decisions."""


@dataclass(frozen=True)
class UserState:
    """What the user remembers between decisions."""

    choice: int | None = None
    """The input pushed (index into the table's inputs), None while the stick is let go."""
    since: int = 0
    """Control steps since the choice was made."""
    best: float = math.inf
    """Closest distance to the goal since the choice."""
    last_progress: int = 0
    """``since`` at the last progress."""
    excluded: frozenset[int] = frozenset()
    """Inputs given up (no progress, or the wrong way), not tried again until the goal is reached or overshot, or
    every input is given up."""
    settled: bool = False
    """Let go at the goal."""
    last_error: tuple[float, ...] | None = None
    """goal - x at the previous decision (an overshoot flips it)."""
    switches: int = 0
    """Inputs given up as bringing nothing, so far."""


def decide(x: np.ndarray, goal: np.ndarray, table: Practice, state: UserState, rule: Rule
           ) -> tuple[np.ndarray, UserState]:
    """The input the user pushes now, from the current value ``x`` of the variable alone (no look-ahead), and the
    state to pass to the next decision (one call per decision, every ``rule.period`` control steps)."""
    x, goal = np.atleast_1d(np.asarray(x, dtype=np.float64)), np.atleast_1d(np.asarray(goal, dtype=np.float64))
    error = goal - x
    dist = float(np.linalg.norm(error))
    d = table.latent_dim
    if dist <= rule.tolerance or (state.settled and dist <= rule.resume):
        return np.zeros(d), UserState(settled=True, last_error=tuple(error), switches=state.switches)
    choice, excluded, switches = state.choice, state.excluded, state.switches
    since, best, last = state.since + rule.period, state.best, state.last_progress
    overshoot = state.last_error is not None and float(np.dot(error, state.last_error)) < 0
    if overshoot or state.settled:
        choice, excluded = None, frozenset()
    if choice is not None:
        # Until the input has reached the stick, what moves is the input before: the reference follows the variable.
        if since <= rule.lag_steps or dist < best - rule.progress:
            best, last = dist, since
        wrong_way = dist > best + rule.tolerance  # it took the variable away from the goal: given up at once
        if wrong_way or since - last >= table.reach(choice) + rule.patience_steps:
            excluded, choice, switches = excluded | {choice}, None, switches + 1
    n = table.directions
    rates = table.rates(x)
    toward = rates @ (error / dist)  # each input's learned approach to the goal per control step
    order = sorted((i for i in range(len(rates)) if i not in excluded), key=lambda i: (-toward[i], i))
    if not order:  # every input tried: start over
        excluded = frozenset()
        order = sorted(range(len(rates)), key=lambda i: (-toward[i], i))
    pick = order[0]
    if (pick < n and table.speed[pick] * rule.lag_steps > dist and toward[pick + n] > 0
            and pick + n not in excluded):  # near: at full speed it would pass the goal before a correction acts
        pick += n
    if pick != choice:
        choice, since, best, last = pick, 0, dist, 0
    z = np.asarray(table.inputs[pick], dtype=np.float64)
    return z, UserState(choice=choice, since=since, best=best, last_progress=last, excluded=excluded,
                        last_error=tuple(error), switches=switches)


# ----- the hand on the stick -----

class _Hand:
    """A participant's hand on the stick, as :class:`ula.study.participants.SimulatedStick` models it: a decision
    every ``replan_steps`` control steps (held in between), reaching the stick ``reaction_steps`` late, with noise
    on each axis while pushed, read through the stick's deadband."""

    def __init__(self, limits: Limits, stick: StickConfig, latent_dim: int, rng: np.random.Generator) -> None:
        self.limits, self.stick, self.latent_dim, self.rng = limits, stick, latent_dim, rng
        self._queue: deque[tuple[np.ndarray, np.ndarray]] = deque(
            [(np.zeros(2), np.zeros(latent_dim))] * limits.reaction_steps)
        self._last = (np.zeros(2), np.zeros(latent_dim))

    def stick_of(self, z: np.ndarray) -> np.ndarray:
        """The raw stick for input ``z``: a 1-D latent is the vertical axis."""
        return np.array([0.0, z[0]]) if self.latent_dim == 1 else np.asarray(z[:2], dtype=np.float64)

    def tick(self, k: int, choose: Any) -> tuple[np.ndarray, np.ndarray]:
        """Control step ``k``: calls ``choose()`` for the intended input where a decision is due; returns (z read by
        the decoder, the intended input now on the stick)."""
        if k % self.limits.replan_steps == 0:
            z = np.asarray(choose(), dtype=np.float64)
            raw = self.stick_of(z)
            raw = raw + self.rng.normal(0.0, self.limits.noise, 2) * bool(np.any(raw))
            wanted = (np.clip(raw, -1.0, 1.0), z)
        else:
            wanted = self._queue[-1] if self._queue else self._last
        self._queue.append(wanted)
        self._last = self._queue.popleft()
        u = apply_stick(self._last[0], self.stick)
        return (u[1:2].copy() if self.latent_dim == 1 else u[:2].copy()), self._last[1]


# ----- the user -----

@dataclass(frozen=True)
class Variable:
    """The task's variable: where it sits in the observation, its regions and its range."""

    index: slice
    edges: list[float] | None
    span: float

    @classmethod
    def of(cls, env: PandaTaskEnv) -> Variable:
        """The first ``latent_dim`` entries of the state error, ranged by the coverage edges; 1-D regions are their
        bins, 2-D has one region."""
        start, d, edges = error_entries(env, "the person-like user")
        return cls(slice(start, start + d), edges if d == 1 else None, edges[-1] - edges[0])


class PersonLikeUser:
    """A person with a joystick who practised: :meth:`practice` (or :meth:`use` a table practised before), then
    :func:`run_episode`.

    Args:
        config: settings.
    """

    def __init__(self, config: PersonConfig | None = None) -> None:
        self.config = config or PersonConfig()
        self.table: Practice | None = None
        self.decoder: DecoderFile | None = None
        self.limits: Limits | None = None
        self.rule: Rule | None = None
        self.variable: Variable | None = None
        self.state = UserState()
        self._hand: _Hand | None = None
        self._step = 0
        self.switches = 0
        """Inputs given up as bringing nothing in the episode so far."""

    def practice(self, env_name: str, decoder: DecoderFile) -> Practice:
        """Practise ``decoder`` on ``env_name`` for ``practice_s`` of simulated time and learn the table (kept for
        the trials, and returned)."""
        cfg = self.config
        env = envs.make(env_name)
        try:
            base: PandaTaskEnv = env.unwrapped
            decoder.check_env(base.spec.id, base.layout)
            variable = Variable.of(base)
            lim = limits(cfg, base.control_dt)
            hold = _steps(cfg.hold_s, base.control_dt, "hold_s", 1)
            if hold > EPISODE_STEPS:
                raise ConfigError(f"PersonConfig.hold_s: at most an episode ({EPISODE_STEPS * base.control_dt} s), "
                                  f"got {cfg.hold_s}")
            budget = max(1, round(cfg.practice_s / base.control_dt))
            per_reset = EPISODE_STEPS // hold
            n_resets = math.ceil(budget / (per_reset * hold))
            spots = placements(env_name, n_resets, cfg.practice_seed)
            starts = base.start_options()
            moves = held_inputs(base.latent_dim, cfg.half)
            order_rng = np.random.default_rng([cfg.seed, cfg.practice_seed, 1])
            # Practice holds each input from its first step (no reaction delay): the reach time is counted from the
            # push reaching the stick, and the trial adds the reaction time to it.
            hand = _Hand(dataclasses.replace(lim, reaction_steps=0), cfg.stick, base.latent_dim,
                         np.random.default_rng([cfg.seed, cfg.practice_seed, 2]))
            queue: list[int] = []
            records: list[HoldRecord] = []
            used = resets = 0
            for r in range(n_resets):
                if used >= budget:
                    break
                resets += 1
                options = {**starts[r % len(starts)], "placement": spots[r], "q": envs.robot.HOME_Q}
                obs, _ = env.reset(seed=cfg.practice_seed + r, options=options)
                for j in range(per_reset):
                    steps = min(hold, budget - used)
                    if steps <= 0:
                        break
                    if not queue:
                        queue = [int(i) for i in order_rng.permutation(len(moves))]
                    i = queue.pop(0)
                    x = [obs[variable.index].copy()]
                    for t in range(steps):
                        z, _ = hand.tick(t, lambda i=i: moves[i])
                        obs, *_ = env.step(decoder(z[None], obs)[0])
                        x.append(obs[variable.index].copy())
                    used += steps
                    records.append(HoldRecord(i, np.array(x), first=j == 0))
        finally:
            env.close()
        table = learn(records, moves, variable.edges, variable.span, cfg.dead_zone * variable.span, cfg.min_samples)
        table.env, table.steps, table.resets, table.placement_seed = str(env_name), used, resets, cfg.practice_seed
        self.use(table, decoder)
        return table

    def use(self, table: Practice, decoder: DecoderFile) -> None:
        """Drive ``decoder`` with ``table`` (from :meth:`practice`, perhaps written and read back)."""
        if table.latent_dim != decoder.latent_dim:
            raise ConfigError(f"practice table of a {table.latent_dim}-D latent for a {decoder.latent_dim}-D decoder")
        self.table, self.decoder = table, decoder
        self.limits = None  # made for the env's control period at the first reset

    def make_rule(self, control_dt: float) -> Rule:
        """The decision rule's constants for the table's variable and this user's limits."""
        if self.table is None:
            raise ConfigError("the person-like user has not practised: call practice() or use() first")
        cfg, table = self.config, self.table
        lim = limits(cfg, control_dt)
        self.limits = lim
        patience = round(cfg.patience_s / control_dt)
        return Rule(tolerance=cfg.tolerance * table.span, resume=cfg.resume * cfg.tolerance * table.span,
                    progress=table.dead, lag_steps=lim.reaction_steps + lim.replan_steps, patience_steps=patience,
                    period=lim.replan_steps)

    def reset(self, env: PandaTaskEnv, seed: int) -> None:
        """Start an episode on ``env`` (the stick let go; the noise seeded by ``config.seed`` and ``seed``)."""
        if self.table is None or self.decoder is None:
            raise ConfigError("the person-like user has not practised: call practice() or use() first")
        self.decoder.check_env(env.spec.id if env.spec else self.decoder.env_id, env.layout)
        self.variable = Variable.of(env)
        self.rule = self.make_rule(env.control_dt)
        assert self.limits is not None
        self._hand = _Hand(self.limits, self.config.stick, self.decoder.latent_dim,
                           np.random.default_rng([self.config.seed, seed]))
        self.state = UserState()
        self._step = 0
        self.switches = 0

    def act(self, obs: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control step: (z for the decoder, the intended input on the stick now)."""
        assert self._hand is not None and self.variable is not None and self.rule is not None
        assert self.table is not None
        target = np.asarray(goal, dtype=np.float64)[:self.table.latent_dim]

        def choose() -> np.ndarray:
            z, self.state = decide(obs[self.variable.index], target, self.table, self.state, self.rule)
            self.switches = self.state.switches
            return z

        out = self._hand.tick(self._step, choose)
        self._step += 1
        return out


def run_episode(env: Any, user: PersonLikeUser, goal: np.ndarray, options: dict[str, Any], seed: int
                ) -> dict[str, Any]:
    """Drive one episode toward ``goal`` (over the task's error entries; the user aims the first ``latent_dim``)
    and measure it as :func:`ula.human.run_episode` does.

    Returns:
        dict with 'final_error', 'closest_error' and 'trajectory' (over every error entry, as the simulated human's),
        'z' (inputs the decoder got: noise and deadband included), 'input_changes' (control steps whose intended
        input, as it reached the stick, differs from the one before, from a released stick: the noise is not a
        change), 'searches' and 'detours' (0: the user plans nothing), 'off_table', and 'switches' (inputs given up
        as bringing nothing).
    """
    base: PandaTaskEnv = env.unwrapped
    obs, _ = env.reset(seed=seed, options=options)
    user.reset(base, seed)
    assert user.decoder is not None
    goal = np.asarray(goal, dtype=np.float64)
    err = slice(*base.layout.error_slice)
    trajectory = [obs[err].copy()]
    applied, intended = [], [np.zeros(user.decoder.latent_dim)]
    done = False
    while not done:
        z, meant = user.act(obs, goal)
        obs, _, terminated, truncated, _ = env.step(user.decoder(z[None], obs)[0])
        trajectory.append(obs[err].copy())
        applied.append(z)
        intended.append(meant)
        done = terminated or truncated
    traj = np.array(trajectory)
    dist = np.linalg.norm(traj - goal, axis=1)
    held = np.array(intended)
    return {
        "final_error": float(dist[-1]),
        "closest_error": float(dist.min()),
        "trajectory": traj.tolist(),
        "z": np.array(applied).tolist(),
        "input_changes": int(np.any(held[1:] != held[:-1], axis=1).sum()),
        "searches": 0,
        "detours": 0,
        "off_table": base.off_table(),
        "switches": user.switches,
    }


def evaluate(env_name: str, decoder: DecoderFile, config: Any, person: PersonConfig | None = None) -> dict[str, Any]:
    """The person-like user's evaluation of ``decoder``: one practice, then the episodes of ``config`` (an
    :class:`ula.evaluate.EvalConfig`: the simulated human's placements, starts and goals, seeded as it seeds them),
    summarised as :func:`ula.evaluate.evaluate` summarises its own, with the practice table under ``practice``."""
    from ula.evaluate import _cases, _summary

    user = PersonLikeUser(person)
    table = user.practice(env_name, decoder)
    env = envs.make(env_name)
    episodes = []
    try:
        for i, (placement, start, goal) in enumerate(_cases(env_name, config)):
            options = {**start, "placement": placement, "q": envs.robot.HOME_Q}
            r = run_episode(env, user, goal, options, seed=config.placement_seed + i)
            episodes.append({"placement": placement, "start": {k: float(v) for k, v in start.items()},
                             "goal": [float(x) for x in goal], "final_error": r["final_error"],
                             "closest_error": r["closest_error"], "final_state": r["trajectory"][-1],
                             "off_table": r["off_table"], "switches": r["switches"],
                             **{k: r[k] for k in ("input_changes", "searches", "detours")}})
    finally:
        env.close()
    return {**_summary(episodes), "practice": table.to_dict(), "human": "person"}
