"""The simulated human of the paper's evaluation, and its metrics.

At each control step the simulated human picks ``z = argmin_{z in Z} J(z)`` over a grid Z of [-1, 1]^d that
contains z = 0 (the released stick), with the simulator as the transition model T:

    J(z) = ||s*_O - s_O(T^H(s, phi(z, s)))||^2 + robot_weight * d(ee, nearest object)^2 (after the same H steps)

* Look-ahead: each candidate z is held for ``horizon`` control steps (H), as a person holds the stick; the
  action is re-decoded from the simulated state at every step (a_h = phi(z, s_h)), and the physics is run
  with ``mujoco.rollout`` from the exact current physics state, all candidates at once.
* Robot part of the goal: s* over object state alone is flat until the arm touches the object (no z changes
  s_O), so the goal's robot part is "end-effector at the object" (the same shaping as the pre-training
  reward), weighted so that object error dominates once the object moves. The same objective serves every
  method, so the comparison stays fair.
* Detours: the greedy choice stalls where the goal is only reached by first moving away from it (a drawer that
  must be pushed in a little for the hand to hook its handle, then pulled). With ``detour`` > 0, when no held z
  lowers J the human also weighs two-stroke plans -- z1 held for ``detour`` steps, then z2 for as many, every
  pair of the grid -- and, if the best one brings the object closer to the goal by more than ``detour_gain``,
  carries out both strokes before deciding afresh, as a person tries a two-move manoeuvre when no single push
  helps. A search that found nothing is not repeated until the state has changed. ``detour`` = 0 is the
  greedy human alone. With ``detour_release`` it lets go of the stick mid-plan once releasing it would end no
  worse than the plan (the goal reached on the way); without it, it carries every plan out.
* Stopping: the human keeps the stick released (z = 0, which the decoder maps to zero velocity) unless some
  z lowers J by more than ``tolerance`` -- as a person lets go of the stick when no push helps. Once the
  stick is released and nothing moves, the human stays put (the same state gives the same choice).
* Exact shortcuts (``shortcuts``, on by default; off: the reference path, kept for tests and benchmarks): the
  same decisions, bit for bit, for less simulation. The physics of one look-ahead row (one plan, one control
  step) depends on nothing but its state and its control -- ``mujoco.rollout`` starts each row afresh, its
  warm-start zeroed -- so a row already run from the same state, with the same decoded control, is taken from
  the look-ahead just made instead of being run again (the first strokes of a two-stroke search hold the same
  inputs from the same state for ``horizon`` steps; reused wherever the decoder gives the same bits in the
  search's batch as in the look-ahead's), and a :class:`LookaheadCache` shared by the episodes of one placement and
  start (their goals, and the greedy and the two-stroke human on one decoder) hands back whole look-aheads made
  from the same state, keyed by the exact bytes of everything they read. Nothing is reused on a near match.
* What J compares (:class:`Objective`): by default the env's state-error entries and the hand's distance to the
  nearest object; a task of several steps (the household trial) aims it at other entries and at one place for
  the hand (e.g. the cup's grasp) step by step, with :meth:`SimulatedHuman.aim`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Annotated, Any

import mujoco
import numpy as np
from mujoco import rollout
from pydantic import Field

from ula.envs.base import MUTABLE_MODEL_FIELDS, PandaTaskEnv
from ula.errors import ConfigError
from ula.latent import DecoderFile
from ula.settings import NonNegative, NonNegativeFloat, Positive, PositiveFloat, settings

CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_EQ_ACTIVE)
"""What the look-ahead's control vectors hold: the actuator controls and which equalities are on."""
DETOUR_RETRY = 5e-3
"""Change of the observation (rad, m) after which a two-stroke search that found nothing is tried again."""


@settings
class HumanConfig:
    """Settings of the simulated human."""

    grid: Annotated[int, Field(ge=3)] = 11
    """Candidate values per latent dimension (odd, so z = 0 is one of them)."""
    horizon: Positive = 8
    """Control steps each candidate is held for in the look-ahead (0.8 s at 10 Hz)."""
    robot_weight: NonNegativeFloat = 0.1
    """Weight of the squared end-effector-to-object distance in J."""
    tolerance: NonNegativeFloat = 1e-5
    """Least decrease of J (m^2) worth pushing the stick for; otherwise z = 0."""
    replan_every: Positive = 2
    """Control steps between decisions; z is held in between (0.2 s, a person's reaction time)."""
    threads: Positive = 2
    """Threads of ``mujoco.rollout``."""
    rest_tolerance: NonNegativeFloat = 1e-6
    """Largest change of the state (rad, m) that counts as "nothing moved" after releasing the stick."""
    detour: NonNegative = 0
    """Control steps of each stroke of the two-stroke plans weighed when no held z lowers J (0: greedy only; a
    multiple of ``replan_every``)."""
    detour_gain: PositiveFloat = 0.005
    """Least decrease of the object error (m, the state error's units) a two-stroke plan must bring."""
    detour_release: bool = False
    """Let go of the stick during a two-stroke plan as soon as releasing it (z = 0 held for ``horizon`` steps) ends
    at a J no worse than the plan's, as a person stops a manoeuvre on seeing the goal reached; False follows every
    plan to its end, even past the goal."""
    max_candidates: Annotated[int, Field(ge=3)] | None = None
    """Cap on the number of candidates grid^d per decision (None: no cap): the grid shrinks to the largest odd
    size within it, e.g. 25 keeps 11 values for a 1-D latent and 5 x 5 for a 2-D one. The look-ahead's cost is
    proportional to the candidates."""

    def grid_size(self, latent_dim: int, cap: int | None = None) -> int:
        """Candidate values per dimension for a ``latent_dim``-D latent: ``grid``, shrunk to the largest odd size
        whose grid^d is within ``max_candidates`` and ``cap``."""
        caps = [c for c in (self.max_candidates, cap) if c is not None]
        g = self.grid
        while caps and g > 3 and g ** latent_dim > min(caps):
            g -= 2
        return g

    def __post_init__(self) -> None:
        if self.grid % 2 == 0:
            raise ConfigError(f"human.grid must be odd (z = 0 must be a choice), got {self.grid}")
        if self.detour % self.replan_every:
            raise ConfigError(f"human.detour must be a multiple of human.replan_every ({self.replan_every}), "
                              f"got {self.detour}")


@dataclass(frozen=True)
class Objective:
    """What J measures: ``entries`` of the object state (names of ``env.object_names``) against the goal, and the
    squared distance of the end-effector to ``site`` (+ ``offset``, m), weighted by ``reach_weight``.

    ``entries`` None: the env's state-error entries; ``site`` None: the nearest object contact site (the default
    shaping); ``reach_weight`` None: ``HumanConfig.robot_weight``.
    """

    entries: tuple[str, ...] | None = None
    site: str | None = None
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reach_weight: float | None = None


def latent_grid(grid: int, latent_dim: int) -> np.ndarray:
    """(grid^d, d) candidate inputs over [-1, 1]^d, z = 0 first."""
    axis = np.linspace(-1.0, 1.0, grid)
    z = np.array(list(itertools.product(axis, repeat=latent_dim)))
    order = np.argsort(np.linalg.norm(z, axis=1), kind="stable")
    return z[order]


def _bytes_key(arrays: tuple[np.ndarray, ...]) -> tuple[tuple[str, tuple[int, ...], bytes], ...]:
    """The exact content of ``arrays`` as a hashable key: dtype, shape and bytes of each (no rounding: two keys are
    equal only where every bit is)."""
    return tuple((a.dtype.str, a.shape, a.tobytes()) for a in (np.asarray(x) for x in arrays))


_Lookahead = tuple[list[np.ndarray], list[float], tuple[np.ndarray, ...]]
"""What a look-ahead leaves for any goal: each plan's end object state and end distance of the hand from where the
objective wants it (what J and the object error are computed from), and the end states (physics, observation,
control)."""


class _RunStep:
    """One control step of a look-ahead that ran: its rows' states and controls going in, and their end states and
    observations, with an index by the exact bytes of (state, control) made on first use."""

    def __init__(self, states: np.ndarray, ctrl: np.ndarray, after: np.ndarray, seen: np.ndarray) -> None:
        self.states, self.ctrl, self.after, self.seen = states, ctrl, after, seen
        self._index: dict[bytes, int] | None = None

    def find(self, key: bytes) -> int | None:
        if self._index is None:
            self._index = {self.states[i].tobytes() + self.ctrl[i].tobytes(): i for i in range(len(self.states))}
        return self._index.get(key)


class LookaheadCache:
    """Look-aheads (:meth:`SimulatedHuman.simulate`) by their exact inputs, shared by the simulated humans that drive
    one environment with one decoder.

    A look-ahead's physics and decoded actions do not depend on the goal, so the episodes of one placement and start
    state, which differ in goal alone, make the same look-aheads from the same states until their choices part; and
    the greedy and the two-stroke human choose alike until the first two-stroke plan. The key holds every bit the
    look-ahead reads: the start states, observations and controls, the plans, which equalities are on, the model
    arrays a task changes between episodes (:data:`ula.envs.base.MUTABLE_MODEL_FIELDS`) and the objective; a
    near match is a miss. :meth:`clear` it between placements to bound its memory.

    Args:
        env: the (unwrapped) environment the humans drive.
        decoder: their decoder.
    """

    def __init__(self, env: PandaTaskEnv, decoder: DecoderFile) -> None:
        self.env = env
        self.decoder = decoder
        self._entries: dict[Any, _Lookahead] = {}
        self.hits = 0
        """Look-aheads handed back instead of run."""
        self.misses = 0
        """Look-aheads run (and kept)."""

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        """Forget every look-ahead kept (the counts stay)."""
        self._entries.clear()

    def get(self, key: Any) -> _Lookahead | None:
        found = self._entries.get(key)
        if found is None:
            self.misses += 1
        else:
            self.hits += 1
        return found

    def put(self, key: Any, value: _Lookahead) -> None:
        for a in value[2]:
            a.flags.writeable = False  # handed to every later caller: none may change it
        self._entries[key] = value


class SimulatedHuman:
    """Greedy goal-directed user of a decoder in one environment.

    Args:
        env: the (unwrapped) task environment being driven.
        decoder: the latent-action decoder.
        config: settings.
        shortcuts: take the exact shortcuts (the module's docstring: identical decisions); False runs the
            reference look-ahead, one rollout of every row.
        cache: look-aheads shared with other humans on this env and decoder (:class:`LookaheadCache`; with
            ``shortcuts`` only); None keeps none across decisions.
    """

    def __init__(self, env: PandaTaskEnv, decoder: DecoderFile, config: HumanConfig, shortcuts: bool = True,
                 cache: LookaheadCache | None = None) -> None:
        decoder.check_env(env.spec.id if env.spec else decoder.env_id, env.layout)
        if cache is not None and (cache.env is not env or cache.decoder is not decoder):
            raise ConfigError("a look-ahead cache serves the humans of one environment and one decoder: make one "
                              "per (env, decoder) pair")
        self.env = env
        self.decoder = decoder
        self.config = config
        self.shortcuts = shortcuts
        self.cache = cache if shortcuts else None
        # The observation assembled from the state's joint positions and object_state, as PandaTaskEnv.observation
        # does, unless a task defines its own.
        self._lean_obs = (type(env).observation is PandaTaskEnv.observation
                          and type(env).joint_positions is PandaTaskEnv.joint_positions)
        self._rows: list[list[_RunStep]] = []
        self._rows_from: Any = None
        self.candidates = latent_grid(config.grid_size(decoder.latent_dim), decoder.latent_dim)
        # Strokes of the two-stroke plans: at most ``grid`` inputs each (11 for 1-D, 3 x 3 for 2-D), so that the
        # pairs stay ~grid^2.
        self.strokes = latent_grid(config.grid_size(decoder.latent_dim, cap=config.grid), decoder.latent_dim)
        self._pool = rollout.Rollout(nthread=config.threads)
        self._scratch = [mujoco.MjData(env.model) for _ in range(config.threads)]
        self._probe = mujoco.MjData(env.model)
        self._state_q, self._state_act, self._state_qd = env.physics_state_indices()
        self.objective: Objective | None = None
        self.aim(Objective())

    def aim(self, objective: Objective) -> None:
        """Measure J by ``objective`` from now on (a new objective forgets the decisions and plans made so far)."""
        if objective == self.objective:
            return
        env = self.env
        names = env.error_names if objective.entries is None else objective.entries
        self._err = np.array([env.object_names.index(n) for n in names], dtype=np.intp)
        self._site = None if objective.site is None else env.model.site(objective.site).id
        self._offset = np.array(objective.offset, dtype=np.float64)
        self._reach_weight = self.config.robot_weight if objective.reach_weight is None else objective.reach_weight
        self.objective = objective
        self.reset()

    def close(self) -> None:
        """Stop the look-ahead thread pool."""
        self._pool.close()

    def error(self, data: mujoco.MjData, goal: np.ndarray) -> float:
        """Distance of the objective's object entries in ``data`` from ``goal`` (kinematics must be current)."""
        return float(np.linalg.norm(self.env.object_state(data)[self._err] - goal))

    def reach(self, data: mujoco.MjData) -> float:
        """Distance of the end-effector from where the objective wants it, m."""
        if self._site is None:
            return self.env.ee_to_object(data)
        return float(np.linalg.norm(data.site_xpos[self._site] + self._offset - self.env.ee_position(data)))

    def distance(self, data: mujoco.MjData, goal: np.ndarray) -> float:
        """How far ``data`` is from meeting the objective: the object error, or, where the objective has no object
        entries, the end-effector's distance from where it wants it."""
        return self.error(data, goal) if len(self._err) else self.reach(data)

    def cost(self, data: mujoco.MjData, goal: np.ndarray) -> float:
        """J for the state held in ``data`` (kinematics must be current)."""
        err = self.env.object_state(data)[self._err] - goal
        return float(err @ err + self._reach_weight * self.reach(data) ** 2)

    def lookahead(self, goal: np.ndarray) -> np.ndarray:
        """J of every candidate z held for ``horizon`` control steps, re-decoded at every step."""
        plans = np.repeat(self.candidates[:, None, :], self.config.horizon, axis=1)
        return self.simulate(goal, plans)[0]

    def simulate(self, goal: np.ndarray, plans: np.ndarray, start: tuple[np.ndarray, ...] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """Run plans of inputs, (n, steps, d), one z per control step, from the current state or from ``start``.

        With :attr:`shortcuts`, :meth:`_simulate_exact` (the same result, bit for bit, from less physics);
        otherwise :meth:`_simulate_reference`.

        Returns:
            J and the object error at the end of each plan, and the end states (physics state, observation,
            control) to continue from (read-only where they came from a :class:`LookaheadCache`).
        """
        if self.shortcuts:
            return self._simulate_exact(goal, plans, start)
        return self._simulate_reference(goal, plans, start)

    def _simulate_reference(self, goal: np.ndarray, plans: np.ndarray, start: tuple[np.ndarray, ...] | None = None
                            ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """:meth:`simulate` without shortcuts: every row of every step rolled out, every end measured by
        :meth:`cost` and :meth:`error` (the reference the exact shortcuts are checked against)."""
        env = self.env
        n = len(plans)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        if start is None:
            start = (env.physics_state()[None], env.observation()[None], env.data.ctrl[None])
        states, obs, ctrl = (np.repeat(x, n // len(x), axis=0) for x in start)
        # Which equalities are on (a grasp weld) is not in the physics state, and mujoco.rollout resets it to the
        # model's default unless the control carries it: every plan keeps the env's (the gripper is not in z).
        eq_active = np.broadcast_to(env.data.eq_active.astype(np.float64), (n, env.n_substeps, env.model.neq))
        self._probe.eq_active[:] = env.data.eq_active
        costs, errors = np.empty(n), np.empty(n)
        for h in range(plans.shape[1]):
            actions = self.decoder(plans[:, h], obs)
            ctrl[:, env.arm_ctrl], states[:, self._state_act] = env.commands(
                actions, states[:, self._state_q], states[:, self._state_act], ctrl[:, env.arm_ctrl],
                states[:, self._state_qd])
            control = np.concatenate([np.repeat(ctrl[:, None, :], env.n_substeps, axis=1), eq_active], axis=2)
            traj, _ = self._pool.rollout(env.model, self._scratch, states, control, nstep=env.n_substeps,
                                         control_spec=CONTROL_SPEC)
            states = traj[:, -1]
            for i in range(n):
                mujoco.mj_setState(env.model, self._probe, states[i], spec)
                mujoco.mj_kinematics(env.model, self._probe)
                obs[i] = env.observation(self._probe)
                if h == plans.shape[1] - 1:
                    costs[i] = self.cost(self._probe, goal)
                    errors[i] = self.error(self._probe, goal)
        return costs, errors, (states, obs, ctrl)

    def _simulate_exact(self, goal: np.ndarray, plans: np.ndarray, start: tuple[np.ndarray, ...] | None
                        ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """:meth:`simulate` by the exact shortcuts: a look-ahead from the :class:`LookaheadCache` where one was
        made from the same inputs, else :meth:`_run_plans`; J and the object error are then computed from the ends
        with the very operations of :meth:`cost` and :meth:`error`."""
        env = self.env
        from_env = start is None
        if from_env:
            start = (env.physics_state()[None], env.observation()[None], env.data.ctrl[None])
        model = b"".join(getattr(env.model, f).tobytes() for f in MUTABLE_MODEL_FIELDS)
        inputs = (model, env.data.eq_active.tobytes(), _bytes_key(start))
        key = found = None
        if self.cache is not None:
            key = (self.objective, inputs, _bytes_key((plans,)))
            found = self.cache.get(key)
        if found is None:
            found = self._run_plans(plans, start, inputs if from_env else None)
            if self.cache is not None:
                self.cache.put(key, found)
        objects, reaches, ends = found
        n = len(plans)
        costs, errors = np.empty(n), np.empty(n)
        for i in range(n):  # cost() and error(), term for term, on the kept end object state and reach
            err = objects[i][self._err] - goal
            costs[i] = float(err @ err + self._reach_weight * reaches[i] ** 2)
            errors[i] = float(np.linalg.norm(err))
        return costs, errors, ends

    def _run_plans(self, plans: np.ndarray, start: tuple[np.ndarray, ...], rows_from: Any) -> _Lookahead:
        """The physics of :meth:`_simulate_reference`, step by step the same, with two exact economies.

        * Rows already run: with ``rows_from`` (the exact inputs of a start at the env's current state), a row
          whose state and decoded control are bitwise those of a row run earlier from the same start (by the
          look-ahead just made) takes that row's end state and observation instead of being rolled out again:
          ``mujoco.rollout`` runs each row on its own, from its state with the warm-start zeroed, so the row's
          physics is a function of those bytes alone. Where batching changes the decoded bits, the row simply
          misses and is run.
        * Observations: the joint positions are copied from the states for all rows at once (what
          ``mj_setState`` puts in ``qpos``), and each end's object state is read once for J, the error and the
          observation.
        """
        env = self.env
        n, steps = len(plans), plans.shape[1]
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        states, obs, ctrl = (np.repeat(x, n // len(x), axis=0) for x in start)
        eq_active = np.broadcast_to(env.data.eq_active.astype(np.float64), (n, env.n_substeps, env.model.neq))
        self._probe.eq_active[:] = env.data.eq_active
        if rows_from is not None and rows_from != self._rows_from:
            self._rows, self._rows_from = [], rows_from
        earlier = self._rows if rows_from is not None else []  # look-aheads run from this very start
        record: list[_RunStep] = []
        nq = len(self._state_q)
        objects: list[np.ndarray] = [np.empty(0)] * n
        reaches: list[float] = [0.0] * n
        for h in range(steps):
            last = h == steps - 1
            actions = self.decoder(plans[:, h], obs)
            ctrl[:, env.arm_ctrl], states[:, self._state_act] = env.commands(
                actions, states[:, self._state_q], states[:, self._state_act], ctrl[:, env.arm_ctrl],
                states[:, self._state_qd])
            run = list(range(n))
            after, seen = np.empty_like(states), np.empty_like(obs)
            ran = [steps_[h] for steps_ in earlier if len(steps_) > h]
            if ran:
                run = []
                for i in range(n):
                    key = states[i].tobytes() + ctrl[i].tobytes()
                    for step in ran:
                        j = step.find(key)
                        if j is not None:
                            after[i], seen[i] = step.after[j], step.seen[j]
                            break
                    else:
                        run.append(i)
            if run:
                sub = run if len(run) < n else slice(None)
                control = np.concatenate([np.repeat(ctrl[sub, None, :], env.n_substeps, axis=1), eq_active[sub]],
                                         axis=2)
                traj, _ = self._pool.rollout(env.model, self._scratch, states[sub], control, nstep=env.n_substeps,
                                             control_spec=CONTROL_SPEC)
                after[sub] = traj[:, -1]
                if self._lean_obs:
                    seen[sub, :nq] = after[sub][:, self._state_q]
            for i in run:
                mujoco.mj_setState(env.model, self._probe, after[i], spec)
                mujoco.mj_kinematics(env.model, self._probe)
                if self._lean_obs:
                    held = env.object_state(self._probe)
                    seen[i, nq:] = held
                else:
                    seen[i] = env.observation(self._probe)
                    if last:
                        held = env.object_state(self._probe)
                if last:
                    objects[i] = np.array(held)  # a copy: kept past the probe's next state
                    reaches[i] = self.reach(self._probe)
            if rows_from is not None:
                record.append(_RunStep(states, ctrl.copy(), after, seen))
            if last and len(run) < n:
                for i in sorted(set(range(n)) - set(run)):
                    mujoco.mj_setState(env.model, self._probe, after[i], spec)
                    mujoco.mj_kinematics(env.model, self._probe)
                    objects[i] = np.array(env.object_state(self._probe))
                    reaches[i] = self.reach(self._probe)
            # The next step's commands write into its states: a recorded step keeps its own.
            states, obs = (after.copy() if rows_from is not None else after), seen
        if rows_from is not None:
            self._rows.append(record)
        return objects, reaches, (states, obs, ctrl)

    def reset(self) -> None:
        """Forget the previous decisions and plans (call at the start of an episode)."""
        self._rows, self._rows_from = [], None
        self._rest: tuple[np.ndarray, np.ndarray, float] | None = None
        self._plan: list[tuple[np.ndarray, float]] = []
        self._failed: tuple[np.ndarray, np.ndarray] | None = None
        self.searches = 0
        """Two-stroke searches this episode (each weighs every pair of strokes): effort a person could not spend."""
        self.detours = 0
        """Two-stroke plans followed this episode."""

    def plan_detour(self, goal: np.ndarray) -> bool:
        """Search the two-stroke plans; queue the best one if it brings the object closer to the goal by more than
        ``detour_gain`` (returns whether it did)."""
        cfg = self.config
        now = self.error(self.env.data, goal)
        obs = self.env.observation()
        if now <= cfg.detour_gain or (self._failed is not None and np.array_equal(goal, self._failed[1])
                                      and np.max(np.abs(obs - self._failed[0])) < DETOUR_RETRY):
            return False
        first, k = self.strokes[1:], len(self.strokes)  # strokes[0] is z = 0
        self.searches += 1
        _, _, ends = self.simulate(goal, np.repeat(first[:, None], cfg.detour, axis=1))
        second = np.repeat(np.tile(self.strokes, (len(first), 1))[:, None], cfg.detour, axis=1)
        costs, errors, _ = self.simulate(goal, second, start=tuple(np.repeat(x, k, axis=0) for x in ends))
        best = int(np.argmin(costs))
        if errors[best] >= now - cfg.detour_gain:
            self._failed = (obs, np.array(goal, copy=True))
            return False
        strokes = cfg.detour // cfg.replan_every
        self.detours += 1
        self._plan = [(first[best // k], costs[best])] * strokes + [(self.strokes[best % k], costs[best])] * strokes
        return True

    def _release_beats_plan(self, goal: np.ndarray) -> bool:
        """Whether letting go now ends at a J no worse than the plan under way promises."""
        release = np.repeat(self.candidates[:1, None, :], self.config.horizon, axis=1)  # candidates[0] is z = 0
        return bool(self.simulate(goal, release)[0][0] <= self._plan[-1][1])

    def _next_planned(self) -> tuple[np.ndarray, float]:
        z, cost = self._plan.pop(0)
        return z, float(cost)

    def decide(self, goal: np.ndarray) -> tuple[np.ndarray, float]:
        """Pick z for the current state; returns (z, J of the chosen z).

        A human who let go of the stick while nothing moves keeps it released: if the last choice was z = 0
        and the state has not changed since (within ``rest_tolerance``), the look-ahead would see the same
        state again, so it is skipped. While a two-stroke plan is under way, its next input is returned (with the
        J the plan ends at).
        """
        if self._plan:
            if not (self.config.detour_release and self._release_beats_plan(goal)):
                return self._next_planned()
            self._plan = []
        obs = self.env.observation()
        rest = self._rest
        if (rest is not None and np.array_equal(goal, rest[1])
                and np.max(np.abs(obs - rest[0])) <= self.config.rest_tolerance):
            return self.candidates[0], rest[2]
        costs = self.lookahead(goal)
        best = int(np.argmin(costs))
        if costs[0] - costs[best] <= self.config.tolerance:  # candidates[0] is z = 0
            best = 0
        if best == 0 and self.config.detour > 0 and self.plan_detour(goal):
            self._rest = None
            return self._next_planned()
        self._rest = (obs, np.array(goal, copy=True), float(costs[0])) if best == 0 else None
        return self.candidates[best], float(costs[best])


def run_episode(env: Any, human: SimulatedHuman, goal: np.ndarray, options: dict[str, Any], seed: int
                ) -> dict[str, Any]:
    """Drive one episode toward ``goal`` and measure it.

    Returns:
        dict with 'final_error' (distance between goal and final object state), 'closest_error' (the paper's
        metric: distance to the closest object state reached), 'trajectory' (object error part per step),
        'z' (inputs chosen), and the effort: 'input_changes' (steps whose input differs from the one before,
        starting from a released stick), 'searches' and 'detours' (two-stroke searches made and plans followed),
        'off_table' (objects off the table at the end).
    """
    base: PandaTaskEnv = env.unwrapped
    obs, _ = env.reset(seed=seed, options=options)
    human.reset()
    err = slice(*base.layout.error_slice)
    trajectory = [obs[err].copy()]
    inputs = []
    done = False
    while not done:
        if len(inputs) % human.config.replan_every == 0:
            z, _ = human.decide(goal)
        action = human.decoder(z[None], obs)[0]
        obs, _, terminated, truncated, _ = env.step(action)
        trajectory.append(obs[err].copy())
        inputs.append(z)
        done = terminated or truncated
    traj = np.array(trajectory)
    dist = np.linalg.norm(traj - goal, axis=1)
    held = np.concatenate([np.zeros((1, human.decoder.latent_dim)), np.array(inputs)])
    return {
        "final_error": float(dist[-1]),
        "closest_error": float(dist.min()),
        "trajectory": traj.tolist(),
        "z": held[1:].tolist(),
        "input_changes": int(np.any(held[1:] != held[:-1], axis=1).sum()),
        "searches": human.searches,
        "detours": human.detours,
        "off_table": base.off_table(),
    }
