"""Simulated study participants: goal-directed joystick users with a person's limits, under both conditions.

A participant sees the scene and knows the trial's goals (the current one first). What they do with the stick:

- **Ours** (latent actions): the project's simulated human picks z (a look-ahead over held inputs, with two-stroke
  detours where no held input helps: ``ula.human``), and the participant pushes the stick that way. In a task of
  several steps a coach (:class:`Aim`; ``ula.study.household``) says what the current step is, which latent space it
  needs (the participant presses the toggle to get there) and when to press the gripper.
- **End-Effector**: the participant follows the task's demonstration script with the goals of the trial (hand
  targets: above the handle, hook, pull to the goal, ...) and pushes the stick in the current mode (linear-xy,
  linear-z, angular) toward the target; when the current mode has nothing left to do, they press the toggle
  until the mode that has, which costs them ``switch_steps`` with the stick let go per press; where the script's
  phase wants the gripper open or closed and it is not, they press the gripper button (as long a pause).

Person-like limits, the same in both conditions: decisions every ``replan_steps`` control steps (the stick is
held in between); each decision reaches the stick ``reaction_steps`` late; Gaussian noise on each stick axis;
the stick's deadband (the device's, so an input that small reads as zero, as for a person). Practice and learning
are not simulated.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ula.demos.tasks import SCRIPTS, PhaseFollower
from ula.envs import PandaTaskEnv
from ula.envs.arm import ArmKinematics, rotation_error
from ula.human import HumanConfig, Objective, SimulatedHuman
from ula.latent import DecoderFile
from ula.teleop.devices import Action, InputDevice, InputSample, StickConfig, apply_stick
from ula.teleop.ee_control import EE_MODES, EEConfig, stick_to_twist

Seed = int | Sequence[int]
"""A seed of ``numpy.random.default_rng``: one number or several (e.g. study seed, participant, trial)."""

ANGLE_EASE = 0.2
"""Hand rotation error (rad) within which the stick is eased off (End-Effector)."""
MIN_PUSH = 0.15
"""Least stick deflection a participant gives while the hand still has to move: eased off further, it would
vanish in the (default 0.1) deadband."""


PATIENCE = 30
"""Control steps (3 s) without the object coming :data:`PROGRESS` closer to the goal after which a latent-action
participant tries an input of their own (:meth:`LatentParticipant._stroke`)."""
PROGRESS = 0.002
"""Least approach to the goal that counts as progress (the task's error unit: m or rad)."""
EXPLORE_STEPS = 10
"""Control steps (1 s) a tried input is held (the n-th of a 1-D latent: n times as long)."""
EXPLORE_INPUT = 0.8
"""Stick deflection of a tried input."""


@dataclass(frozen=True)
class Participant:
    """One simulated person's limits.

    Attributes:
        pid: participant id ("P01", ...).
        reaction_steps: control steps (0.1 s each) between seeing the scene and the stick moving.
        replan_steps: control steps a stick position is held before the next decision.
        noise: standard deviation of the stick noise per axis (stick units, full deflection 1).
        gain: how far the stick is pushed at most in End-Effector (fraction of full deflection).
        ease: distance to the hand's target within which the stick is eased off, m (End-Effector).
        switch_steps: control steps with the stick let go per toggle press (End-Effector modes, latent spaces).
    """

    pid: str
    reaction_steps: int
    replan_steps: int
    noise: float
    gain: float
    ease: float
    switch_steps: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def population(n: int, seed: int = 0) -> list[Participant]:
    """``n`` participants with seeded limits: reaction 0.2-0.5 s, decisions every 0.2-0.4 s, stick noise 0.03-0.15,
    push 70-100 % of full, ease-off 2-5 cm, 0.4-1.0 s per mode switch."""
    rng = np.random.default_rng([seed, 18])
    return [Participant(pid=f"P{i + 1:02d}", reaction_steps=int(rng.integers(2, 6)),
                        replan_steps=int(rng.integers(2, 5)), noise=float(rng.uniform(0.03, 0.15)),
                        gain=float(rng.uniform(0.7, 1.0)), ease=float(rng.uniform(0.02, 0.05)),
                        switch_steps=int(rng.integers(4, 11)))
            for i in range(n)]


class GoalSequence:
    """A trial's goals (object states over the task's error entries), reached in order within ``tolerance``."""

    def __init__(self, goals: Sequence[np.ndarray], error_slice: tuple[int, int], tolerance: float) -> None:
        self.goals = [np.asarray(g, dtype=np.float64) for g in goals]
        self.error = slice(*error_slice)
        self.tolerance = tolerance
        self.reached = 0

    @property
    def current(self) -> np.ndarray | None:
        """The goal being worked on (None when all are reached)."""
        return self.goals[self.reached] if self.reached < len(self.goals) else None

    def update(self, obs: np.ndarray, info: Mapping[str, Any] | None = None) -> bool:
        """Count the current goal as reached if ``obs`` is within tolerance of it; True once all are."""
        goal = self.current
        if goal is not None and np.linalg.norm(obs[self.error] - goal) <= self.tolerance:
            self.reached += 1
        return self.current is None


class SubtaskSequence:
    """A trial whose goals are the env's subtasks (``info()["subtasks"]``, e.g. Household's a..e), done in order:
    a subtask counts once every one before it does."""

    def __init__(self, subtasks: Sequence[str]) -> None:
        self.goals = list(subtasks)
        self.reached = 0

    @property
    def current(self) -> str | None:
        """The subtask being worked on (None when all are done)."""
        return self.goals[self.reached] if self.reached < len(self.goals) else None

    def update(self, obs: np.ndarray, info: Mapping[str, Any] | None = None) -> bool:
        """Count the subtasks ``info`` reports done, in order; True once all are."""
        done = (info or {}).get("subtasks", {})
        while self.current is not None and done.get(self.current, False):
            self.reached += 1
        return self.current is None


Goals = GoalSequence | SubtaskSequence
"""A trial's goals: object states, or the env's subtasks."""


@dataclass(frozen=True)
class Aim:
    """What a latent-action participant works toward now (a coach's answer in a task of several steps).

    Attributes:
        goal: goal of the objective's object entries; None: nothing to do now (the stick is let go).
        objective: what the simulated human's J measures.
        space: the latent space (decoder, in toggle order) this step needs.
        press: buttons to press before anything else (the gripper).
        label: names the step; the participant's patience starts afresh when it changes.
    """

    goal: np.ndarray | None
    objective: Objective = field(default_factory=Objective)
    space: int = 0
    press: tuple[Action, ...] = ()
    label: str = ""


Coach = Callable[[Goals], Aim]
"""What a participant should do now in a task of several steps, given the trial's goals."""


class SimulatedStick(InputDevice):
    """A simulated participant as an input device of the teleop loop: decides at each decision's first read
    (``tick(k, 0)``), and every read returns that decision's stick (through the deadband) and presses once.

    Subclasses implement :meth:`decide` (the stick a fresh look at the scene calls for, and toggle presses).
    """

    name = "simulated participant"

    def __init__(self, participant: Participant, env: PandaTaskEnv, goals: Goals, stick: StickConfig,
                 seed: Seed) -> None:
        self.participant, self.env, self.goals, self.stick = participant, env, goals, stick
        self.rng = np.random.default_rng(seed)
        self._queue: deque[np.ndarray] = deque([np.zeros(2)] * participant.reaction_steps)
        self._raw = np.zeros(2)
        self._pending: list[Action] = []
        self._pause = 0
        self.step = 0
        """The control step of the decision being made."""

    def connect(self) -> None:
        pass

    def decide(self) -> tuple[np.ndarray, tuple[Action, ...]]:
        """(raw stick (2,) without noise, buttons to press) for the current scene and goal."""
        raise NotImplementedError

    def tick(self, k: int, j: int) -> None:
        """The loop's hook: a decision is due at inner step 0 of every ``replan_steps``-th control step."""
        if j != 0:
            return
        self.step = k
        self.goals.update(self.env.observation(), self.env.info())
        p = self.participant
        if self._pause > 0:
            self._pause -= 1
            wanted = np.zeros(2)
        elif self.goals.current is None:
            wanted = np.zeros(2)
        elif k % p.replan_steps == 0:
            stick, presses = self.decide()
            if presses:
                self._pending += presses
                self._pause = len(presses) * p.switch_steps - 1
                stick = np.zeros(2)
            wanted = stick + self.rng.normal(0.0, p.noise, 2) * bool(np.any(stick))
        else:
            wanted = self._queue[-1] if self._queue else self._raw
        self._queue.append(np.clip(wanted, -1.0, 1.0))
        self._raw = self._queue.popleft()

    def read(self) -> InputSample:
        actions, self._pending = tuple(self._pending), []
        # Read now, like a real device: the loop's watchdog checks that readings are fresh.
        return InputSample(t=time.monotonic(), u=apply_stick(self._raw, self.stick), raw=self._raw.copy(),
                           actions=actions)


class LatentParticipant(SimulatedStick):
    """Drives learned latent actions: the simulated human's z (``ula.human``), pushed on the stick.

    With one decoder and object-state goals the participant works toward the current goal. With a ``coach``
    (a task of several steps, several latent spaces) the coach's :class:`Aim` says what to work toward, in which
    space (the participant presses the toggle until the mapping is there; the spaces are the decoders in toggle
    order) and which buttons to press first.

    Where the objective has not come :data:`PROGRESS` closer for :data:`PATIENCE` control steps (whatever the
    look-ahead advises), the participant tries something (:meth:`_stroke`), and then looks again from where that
    led.
    """

    def __init__(self, participant: Participant, env: PandaTaskEnv, goals: Goals, stick: StickConfig,
                 seed: Seed, decoders: Sequence[DecoderFile], human: HumanConfig, coach: Coach | None = None
                 ) -> None:
        super().__init__(participant, env, goals, stick, seed)
        self.humans = [SimulatedHuman(env, decoder, human) for decoder in decoders]
        self.coach = coach
        self.space = 0
        """The latent space the mapping is in (the toggle's mode: only this participant presses it)."""
        self.explorations = 0
        self._best = (np.inf, 0, "")  # (distance to the aim, control step it was reached, the aim's label)
        self._explore: tuple[np.ndarray, int] | None = None  # (input, last step)

    def aim(self) -> Aim:
        """What to work toward now: the coach's answer, or the current goal with the env's own objective."""
        if self.coach is not None:
            return self.coach(self.goals)
        return Aim(self.goals.current, label=str(self.goals.reached))

    def decide(self) -> tuple[np.ndarray, tuple[Action, ...]]:
        k = self.step
        aim = self.aim()
        if aim.press:
            return np.zeros(2), aim.press
        if aim.space != self.space:
            presses = (aim.space - self.space) % len(self.humans)
            self.space, self._explore = aim.space, None
            return np.zeros(2), (Action.TOGGLE,) * presses
        if aim.goal is None:
            return np.zeros(2), ()
        human = self.humans[self.space]
        human.aim(aim.objective)
        distance = human.distance(self.env.data, aim.goal)
        if self._best[2] != aim.label or distance < self._best[0] - PROGRESS:
            self._best = (distance, k, aim.label)
        if self._explore is not None and k <= self._explore[1]:
            z = self._explore[0]
        else:
            self._explore = None
            z, _ = human.decide(aim.goal)
            if k - self._best[1] >= PATIENCE:
                z, steps = self._stroke(human.decoder.latent_dim)
                self._explore = (z, k + steps - 1)
                self._best = (distance, k + steps, aim.label)
                self.explorations += 1
        return (np.array([0.0, z[0]]) if len(z) == 1 else np.asarray(z[:2], dtype=np.float64)), ()

    def _stroke(self, dim: int) -> tuple[np.ndarray, int]:
        """The next try: with one latent dimension, strokes up and down in turn, each longer than the one
        before (what the stick can reach from here lies along one curve, and this walks it both ways); with two,
        a random direction."""
        i = self.explorations
        if dim == 1:
            return np.array([EXPLORE_INPUT * (1.0 if i % 2 == 0 else -1.0)]), EXPLORE_STEPS * (1 + i)
        direction = self.rng.normal(size=dim)
        return EXPLORE_INPUT * direction / np.linalg.norm(direction), EXPLORE_STEPS

    def close(self) -> None:
        for human in self.humans:
            human.close()


class EndEffectorParticipant(SimulatedStick):
    """Drives the End-Effector baseline along the task's demonstration script, one mode at a time, pressing the
    gripper button where a phase of the script wants the gripper otherwise."""

    def __init__(self, participant: Participant, env: PandaTaskEnv, goals: Goals, stick: StickConfig,
                 seed: Seed, ee: EEConfig) -> None:
        super().__init__(participant, env, goals, stick, seed)
        self.ee = ee
        self.kin = ArmKinematics(env)
        self.mode = 0
        self._script_rng = np.random.default_rng([seed, 1])
        self._follower: PhaseFollower | None = None

    def _start_script(self) -> None:
        given = self.goals.goals[self.goals.reached:] if isinstance(self.goals, GoalSequence) else None
        script = SCRIPTS[self.env.task.name](self.env, self.kin, given_goals=given)
        self._follower = PhaseFollower(script.phases(self._script_rng), self.kin)

    def _needs(self, lin: np.ndarray, ang: np.ndarray, tol: float) -> list[bool]:
        return [bool(np.linalg.norm(lin[:2]) > 0.5 * tol), bool(abs(lin[2]) > 0.5 * tol or abs(ang[2]) > 0.03),
                bool(np.linalg.norm(ang[:2]) > 0.03)]

    def decide(self) -> tuple[np.ndarray, tuple[Action, ...]]:
        if self._follower is None:
            self._start_script()
        now = self._follower.next()
        if now is None:  # the script ran out with goals left: start again from the scene as it is
            self._start_script()
            now = self._follower.next()
        if now is None:
            return np.zeros(2), ()
        phase, target = now
        if phase.gripper is not None and phase.gripper != self.env.gripper_open:
            return np.zeros(2), (Action.GRIPPER,)
        if target is None:
            return np.zeros(2), ()
        # A person aims from where the hand will be once this decision reaches the stick: moved on by the stick
        # inputs already given and not yet acted on (an efference copy), and by one period at its present speed
        # (the arm's lag). Aimed from where the hand is now, a 0.2-0.5 s reaction makes them circle the target.
        p = self.participant
        pos, rot = self.kin.pose()
        dt = self.env.control_dt
        coming = self.kin.jacobian() @ self.env.data.qvel[self.kin.dofs] * dt
        for raw in self._queue:
            coming = coming + stick_to_twist(apply_stick(raw, self.stick), EE_MODES[self.mode], self.ee) * dt
        lin = target[0] - (pos + coming[:3])
        ang = rotation_error(target[1], rot) - coming[3:]
        needs = self._needs(lin, ang, phase.tol)
        presses = 0
        if not needs[self.mode] and any(needs):
            while not needs[(self.mode + presses) % len(EE_MODES)]:
                presses += 1
            self.mode = (self.mode + presses) % len(EE_MODES)
        if presses:
            return np.zeros(2), (Action.TOGGLE,) * presses
        mode = EE_MODES[self.mode]
        if mode == "linear-xy":
            stick = np.array([-lin[1], lin[0]]) / p.ease
        elif mode == "linear-z":
            stick = np.array([-ang[2] / ANGLE_EASE, lin[2] / p.ease])
        else:
            stick = ang[:2] / ANGLE_EASE
        n = float(np.linalg.norm(stick))
        return (stick / n * max(p.gain * min(n, 1.0), MIN_PUSH) if n > 0 else stick), ()
