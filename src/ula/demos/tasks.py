"""Task scripts: the waypoints a demonstrator follows in each environment, derived from the env's state.

A script is a generator of :class:`Phase` objects, created after the env is reset. Each phase names an
end-effector target (a function of the current state, so a target on a moving object follows it) and when the
phase is over: at the target (free motion), or once the object reaches its goal (contact phases, which the
demonstrators follow in short steps). The generator runs lazily, so a later phase sees the state the earlier
ones left. Goals are drawn from the script's generator (or, for a study trial, given), and recorded in
:attr:`Script.goals`. :class:`PhaseFollower` walks the phases one control step at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ula.envs import TASKS, PandaTaskEnv, household, pushing
from ula.envs.arm import ArmKinematics, Pose, rot_axis, rot_z, rotation_error
from ula.errors import ConfigError

UP = np.array([0.0, 0.0, 1.0])


@dataclass
class Phase:
    """One segment of a demonstration.

    Attributes:
        name: what the segment does (for logs and tests).
        target: () -> end-effector pose wanted now.
        contact: the segment moves an object (followed in short steps, at most a few cm ahead).
        done: () -> True once the segment's goal is met; None: done when the target is reached.
        tol: position tolerance of "target reached", m (orientation: 0.05 rad).
        max_steps: control steps after which the segment is given up.
        hold: control steps with the arm still before the segment (the user lets go of the stick).
        gripper: the gripper command during the segment: True open, False closed, None left as it is.
    """

    name: str
    target: Callable[[], Pose]
    contact: bool = False
    done: Callable[[], bool] | None = None
    tol: float = 0.01
    max_steps: int = 40
    hold: int = 0
    gripper: bool | None = None


@dataclass
class Script:
    """Base of the task scripts. Subclasses implement :meth:`start_options` and :meth:`phases`.

    ``given_goals`` (object states over the env's error entries, in order), where a script supports it, replaces
    the goals it would draw: a user study's trial names its goals, a demonstration draws them.
    """

    env: PandaTaskEnv
    kin: ArmKinematics
    goals: list[Any] = field(default_factory=list)
    given_goals: list[np.ndarray] | None = None
    takes_goals: ClassVar[bool] = False
    """Whether the script can follow ``given_goals``."""

    def start_options(self, rng: np.random.Generator) -> dict[str, Any]:
        """Reset options of the episode (default: the env's own start distribution)."""
        return {}

    def phases(self, rng: np.random.Generator) -> Iterator[Phase]:
        raise NotImplementedError

    def _given(self) -> list[np.ndarray] | None:
        if self.given_goals is not None and not type(self).takes_goals:
            raise ConfigError(f"the {self.env.task.name} script draws its own goals; scripts that take given goals: "
                              f"{', '.join(n for n, c in SCRIPTS.items() if c.takes_goals)}")
        return self.given_goals

    def fixed(self, name: str, pos: np.ndarray, rot: np.ndarray, **kw: Any) -> Phase:
        pose = (np.array(pos, dtype=np.float64), rot)
        return Phase(name, lambda: pose, **kw)


def reached(kin: ArmKinematics, target: Pose, tol: float, free_yaw: bool = False) -> bool:
    """Whether the hand is at ``target``: within ``tol`` m and 0.05 rad (``free_yaw``: the turn about the hand's
    own axis does not count)."""
    pos, rot = kin.pose()
    err = rotation_error(target[1], rot)
    if free_yaw:
        err = err - rot[:, 2] * (rot[:, 2] @ err)
    return bool(np.linalg.norm(target[0] - pos) < tol and np.linalg.norm(err) < 0.05)


class PhaseFollower:
    """Walks a script's phases one control step at a time: what a demonstrator (or a simulated study
    participant) should do now.

    Each call of :meth:`next` is one control step: during a phase's ``hold`` steps it returns the phase and no
    target (the stick is let go); then the phase's target, until the phase is done (its ``done`` test, or the
    target reached) or its ``max_steps`` are spent, and the next phase starts in the same call. None once every
    phase is over. ``memory`` is a fresh dict per phase, for the follower's user.
    """

    def __init__(self, phases: Iterator[Phase], kin: ArmKinematics, free_yaw: bool = False) -> None:
        self._phases, self._kin, self._free_yaw = phases, kin, free_yaw
        self.phase: Phase | None = None
        self.memory: dict[str, Any] = {}
        self._held = self._moved = 0
        self._advance()

    def _advance(self) -> None:
        self.phase = next(self._phases, None)
        self.memory, self._held, self._moved = {}, 0, 0

    def next(self) -> tuple[Phase, Pose | None] | None:
        """(phase, target) for this control step, (phase, None) while holding still, None when the script ended."""
        while self.phase is not None:
            phase = self.phase
            if self._held < phase.hold:
                self._held += 1
                return phase, None
            if self._moved < phase.max_steps:
                target = phase.target()
                done = phase.done() if phase.done is not None else reached(self._kin, target, phase.tol,
                                                                           self._free_yaw)
                if not done:
                    self._moved += 1
                    return phase, target
            self._advance()
        return None


class OpeningScript(Script):
    """Hook the closed fingers behind the handle (midway between the bar and the drawer front, 1 cm below the
    bar), then pull the drawer open or push it closed to one or two goal openings (or to the given ones)."""

    def _drawer(self) -> tuple[np.ndarray, np.ndarray]:
        d, m = self.env.data, self.env.model
        body = m.body("drawer").id
        return d.xpos[body], d.xmat[body].reshape(3, 3)

    def hook(self) -> np.ndarray:
        m = self.env.model
        front = m.geom("drawer_front").pos[0] - m.geom("drawer_front").size[0]
        bar = m.site("handle").pos[0] + m.geom("handle_bar").size[0]
        pos, rot = self._drawer()
        return pos + rot @ np.array([0.5 * (front + bar), 0.0, m.site("handle").pos[2] - 0.01])

    def opening(self) -> float:
        return float(self.env.object_state()[0])

    takes_goals = True

    def phases(self, rng: np.random.Generator) -> Iterator[Phase]:
        rot = rot_z(self.env.placement["yaw"]) @ self.kin.home_rot
        axis = -self._drawer()[1][:, 0]  # opening direction, toward the robot
        o = self.opening()
        if (given := self._given()) is not None:
            goals = [float(g[0]) for g in given]
        elif o < 0.04:
            goals = [rng.uniform(0.10, 0.24)]
            if rng.uniform() < 0.5:
                goals.append(rng.uniform(0.0, goals[0] - 0.08))
        elif rng.uniform() < 0.6 or o > 0.21:
            goals = [rng.uniform(0.0, max(o - 0.06, 0.0))]
            if rng.uniform() < 0.4:
                goals.append(rng.uniform(goals[0] + 0.06, 0.25))
        else:
            goals = [rng.uniform(o + 0.04, 0.25)]
        self.goals = [float(g) for g in goals]
        yield self.fixed("above handle", self.hook() + 0.07 * UP, rot)
        yield self.fixed("hook", self.hook(), rot, tol=0.006)
        for g in self.goals:
            yield Phase(f"drawer to {g:.3f} m", lambda g=g: (self.hook() + axis * (g - self.opening()), rot),
                        contact=True, done=lambda g=g: abs(self.opening() - g) < 0.01, max_steps=50, hold=1)
        yield self.fixed("lift", self.kin.pose()[0] + 0.08 * UP, rot, hold=1)


class ScoopingScript(Script):
    """A closed lid is scooped: fingertips under the lip, then up along the lid's arc. A raised lid is pushed
    further open from below or pushed shut from above. Starts: closed (40 %) or raised 0.2-1.2 rad (higher
    lids lean back beyond where a hand pointing down can push them shut)."""

    R_UNDER, R_OVER = 0.22, 0.17  # m from the hinge, along the lid

    def start_options(self, rng: np.random.Generator) -> dict[str, Any]:
        return {"lid_angle": 0.0 if rng.uniform() < 0.4 else float(rng.uniform(0.2, 1.2))}

    def angle(self) -> float:
        return float(self.env.object_state()[0])

    def point(self, r: float, n: float, angle: float) -> np.ndarray:
        """World point at distance r along the lid from the hinge and n off its surface (+ above), lid at angle."""
        d, m = self.env.data, self.env.model
        box = m.body("box").id
        hinge = d.xpos[m.body("lid").id]
        c, s = np.cos(angle), np.sin(angle)
        local = np.array([-r * c + n * s, 0.0, r * s + n * c])
        return hinge + d.xmat[box].reshape(3, 3) @ local

    def phases(self, rng: np.random.Generator) -> Iterator[Phase]:
        rot = rot_z(self.env.placement["yaw"]) @ self.kin.home_rot
        a0 = self.angle()
        if a0 < 0.1:
            goal = float(rng.uniform(0.35, 1.5))
            yield self.fixed("in front of the lip, above", self.point(0.30, -0.02, 0.0) + 0.07 * UP, rot)
            yield self.fixed("in front of the lip", self.point(0.30, -0.02, 0.0), rot, tol=0.008)
            yield self.fixed("under the lip", self.point(self.R_UNDER, -0.02, 0.0), rot, tol=0.006)
        elif rng.uniform() < 0.5 or a0 > 1.0:  # a lid raised past 1 rad is pushed further open
            goal = float(rng.uniform(min(a0 + 0.2, 1.6), 1.7))
            yield self.fixed("below the lid", self.point(self.R_UNDER, -0.06, a0), rot)
            yield self.fixed("under the lid", self.point(self.R_UNDER, -0.018, a0), rot, tol=0.006)
        else:
            goal = float(rng.uniform(0.0, max(a0 - 0.2, 0.0)))
        self.goals = [goal]
        if goal > a0:
            yield Phase(f"scoop to {goal:.2f} rad", lambda: (self.point(self.R_UNDER, -0.01, min(
                self.angle() + 0.25, goal + 0.05)), rot), contact=True, done=lambda: self.angle() > goal - 0.03,
                max_steps=60)
            yield self.fixed("back off", self.kin.pose()[0] - 0.06 * rot_z(self.env.placement["yaw"])[:, 0], rot)
            return
        edge = self.point(0.235, 0.0, a0)
        high = max(edge[2], self.kin.pose()[0][2]) + 0.1
        over = self.point(self.R_OVER, 0.07, a0)
        yield self.fixed("up", np.array([*self.kin.pose()[0][:2], high]), rot)
        yield self.fixed("over the lid", np.array([*over[:2], high]), rot)
        yield self.fixed("above the lid", over, rot)
        yield self.fixed("on the lid", self.point(self.R_OVER, 0.02, a0), rot, tol=0.008)
        yield Phase(f"push shut to {goal:.2f} rad", lambda: (self.point(self.R_OVER, 0.005, max(
            self.angle() - 0.25, goal - 0.05)), rot), contact=True, done=lambda: self.angle() < goal + 0.03,
            max_steps=60)
        yield self.fixed("lift", self.kin.pose()[0] + 0.08 * UP, rot)


class PouringScript(Script):
    """The cup starts upright in the hand (held by the scene's weld; no grasp is needed or modelled): carry its
    mouth above the bowl, tilt it toward one side to a goal tilt at a goal height, and sometimes set it
    upright again. Targets are mouth positions; the hand's target follows from the held cup's offset."""

    def _mouth(self) -> np.ndarray:
        return self.env.data.site_xpos[self.env.model.site("cup_mouth").id].copy()

    def phases(self, rng: np.random.Generator) -> Iterator[Phase]:
        pos, rot0 = self.kin.pose()
        offset = rot0.T @ (self._mouth() - pos)  # mouth in the hand's frame (the cup is rigidly held)
        bowl = self.env.data.site_xpos[self.env.model.site("bowl").id].copy()
        side = float(rng.choice([0.5 * np.pi, -0.5 * np.pi, np.pi, rng.uniform(-np.pi, np.pi)]))
        tilt_axis = np.cross(UP, np.array([np.cos(side), np.sin(side), 0.0]))
        tilt = float(rng.uniform(0.7, 2.0))
        height = float(rng.uniform(0.06, 0.12)) + max(0.0, 0.1 * np.cos(tilt))
        over = bowl + np.array([*rng.uniform(-0.03, 0.03, 2), 0.0])
        self.goals = [{"tilt": tilt, "mouth_height": height}]

        def pose(mouth: np.ndarray, angle: float) -> Pose:
            rot = rot_axis(tilt_axis, angle) @ rot0
            return mouth - rot @ offset, rot

        yield Phase("cup over the bowl", lambda: pose(over + 0.18 * UP, 0.0))
        yield Phase(f"pour at {tilt:.2f} rad", lambda: pose(over + height * UP, tilt), max_steps=60, hold=1)
        if rng.uniform() < 0.6:
            back = float(rng.uniform(0.0, 0.4))
            self.goals.append({"tilt": back})
            yield Phase("set upright", lambda: pose(over + 0.16 * UP, back), max_steps=50, hold=2)


class PushingScript(Script):
    """Put the closed fingertips behind the ball (seen from the goal) at the ball's height and push it toward a
    goal: one of the env's three goal spots or a random spot 8-20 cm away; a second push if the first falls
    more than 4 cm short."""

    def ball(self) -> np.ndarray:
        return self.env.object_state()[:2].copy()

    takes_goals = True

    def phases(self, rng: np.random.Generator) -> Iterator[Phase]:
        given = self._given()
        if given is None:
            b = self.ball()
            if rng.uniform() < 0.5:
                goal = np.array(TASKS["pushing"].goals[rng.integers(3)], dtype=np.float64)
            else:
                ang, dist = rng.uniform(-np.pi, np.pi), rng.uniform(0.08, 0.2)
                goal = np.clip(b + dist * np.array([np.cos(ang), np.sin(ang)]), [0.32, -0.28], [0.72, 0.28])
            given = [goal]
        self.goals = [np.asarray(g, dtype=np.float64) for g in given]
        close_enough = False
        for goal in self.goals:
            close_enough = yield from self._push(goal)
        if not close_enough:
            yield self.fixed("up", self.kin.pose()[0] + 0.08 * UP, self.kin.home_rot)

    def _push(self, goal: np.ndarray) -> Generator[Phase, None, bool]:
        """Up to two pushes toward ``goal``; returns True when the second was not needed."""
        rot = self.kin.home_rot
        r, z = pushing.BALL_RADIUS, 0.03
        for attempt in range(2):
            b = self.ball()
            if attempt and np.linalg.norm(goal - b) < 0.04:
                return True
            direction = (goal - b) / max(np.linalg.norm(goal - b), 1e-6)
            start = np.array([*(b - direction * (r + 0.04)), z])
            yield self.fixed("up", np.array([*self.kin.pose()[0][:2], 0.14]), rot)
            yield self.fixed("above the ball's back", start + 0.11 * UP, rot)
            yield self.fixed("behind the ball", start, rot, tol=0.008)

            def done(direction=direction) -> bool:
                ball = self.ball()
                return bool(np.linalg.norm(goal - ball) < 0.025 or (goal - ball) @ direction < 0.0)

            yield Phase("push", lambda direction=direction: (np.array([*(goal - direction * (r + 0.01)), z]), rot),
                        contact=True, done=done, max_steps=40)
        return False


class ReachingScript(Script):
    """Bring the end-effector to each of the three cups' targets in a random order, pausing at each."""

    def phases(self, rng: np.random.Generator) -> Iterator[Phase]:
        rot = self.kin.home_rot
        order = [int(k) for k in rng.permutation(3)]
        self.goals = order
        for k in order:
            site = self.env.model.site(f"cup{k + 1}").id
            yield self.fixed(f"cup {k + 1}", self.env.data.site_xpos[site].copy(), rot, tol=0.012, hold=2)
        yield Phase("rest", lambda: self.kin.pose(), max_steps=1, hold=2)


class HouseholdScript(Script):
    """The household task's five subtasks in order (:data:`ula.envs.household.SUBTASKS`), with the hand pointing
    down and the gripper worked at the phases that need it:

    a. each clutter cube pushed 13 cm along x, away from the bowl's path toward the user (closed fingers behind it);
    b. the bowl dragged toward the user by the closed fingers inside it, to 4 cm past subtask b's line;
    c. the open hand lowered to the cup's grasp site, closed (the scene's weld grasp), the cup lifted;
    d. the mouth carried 20 cm above the bowl's rim and the cup tilted to 110 deg toward the user, the mouth 15 cm
       above the rim's centre (lower, the hand and wrist pushed the bowl away), until the env reports the pour;
       then set upright;
    e. the cup carried over the bin and let go (gripper open) until it rests inside.

    Started on a scene where some are done (a study participant starts the script again from the scene as it is),
    it leaves out the subtasks the env reports done, and grasps the cup again if it is not in the hand.
    """

    SAFE_Z = 0.16  # m: the fingertips' height for moves between subtasks (above the bowl, the cubes and the bin)
    PUSH_Z = 0.02  # m: fingertips' height when pushing a cube or dragging the bowl
    MOVE = 150  # control steps a move across the table may take (a slow joystick user needs 40 cm / 0.07 m/s)

    def _xy(self, body: str) -> np.ndarray:
        return self.env.data.xpos[self.env.model.body(body).id][:2].copy()

    def _site(self, name: str) -> np.ndarray:
        return self.env.data.site_xpos[self.env.model.site(name).id].copy()

    def _done(self, key: str) -> bool:
        return bool(self.env.info()["subtasks"][key])

    def _up(self, name: str, rot: np.ndarray, **kw: Any) -> Phase:
        return Phase(name, lambda: (np.array([*self.kin.pose()[0][:2], self.SAFE_Z]), rot), **kw)

    def phases(self, rng: np.random.Generator) -> Iterator[Phase]:
        rot = self.kin.home_rot
        self.goals = list(household.SUBTASKS)
        if not self._done("a"):
            yield from self._clear(rot)
        if not self._done("b"):
            yield from self._pull(rot)
        if not self.env.held:  # c, or the cup grasped again after it was lost from the hand
            yield from self._grasp(rot)
        yield from self._pour_and_drop()

    def _clear(self, rot: np.ndarray) -> Iterator[Phase]:
        bowl_x = self._xy("bowl")[0]
        for cube in ("clutter1", "clutter2"):  # a
            if self.env.clutter_moved()[cube] >= household.CLEARED:  # cleared before a restart of the script
                continue
            start = self._xy(cube)
            sign = self.env.away_from_bowl(start[0], bowl_x)
            behind = np.array([start[0] - sign * (household.CLUTTER_HALF + 0.03), start[1], self.PUSH_Z])
            yield self._up(f"up before {cube}", rot, gripper=False)
            yield self.fixed(f"above {cube}", behind + (self.SAFE_Z - self.PUSH_Z) * UP, rot, tol=0.01, max_steps=self.MOVE)
            yield self.fixed(f"behind {cube}", behind, rot, tol=0.008)
            # The hand is aimed where the cube's centre should end up: the push stops once the cube has gone
            # far enough, before the hand gets there (aimed at its own start + SHIFT, the hand left the cube
            # ~2 cm short, and a hand slowing near its target, as a participant's does, short of subtask a).
            end = np.array([start[0] + sign * household.SHIFT, start[1], self.PUSH_Z])
            yield Phase(f"push {cube}", lambda end=end: (end, rot), contact=True, max_steps=60,
                        done=lambda cube=cube, start=start: np.linalg.norm(self._xy(cube) - start) >= household.SHIFT - 0.01)

    def _pull(self, rot: np.ndarray) -> Iterator[Phase]:
        yield self._up("up before the bowl", rot)  # b
        grip = np.array([0.0, -0.045, 0.0])  # inside the bowl, near the wall on the user's side
        inside = lambda: np.array([*self._xy("bowl"), self.PUSH_Z]) + grip
        yield Phase("above the bowl", lambda: (inside() + (self.SAFE_Z - self.PUSH_Z) * UP, rot), max_steps=self.MOVE)
        yield Phase("into the bowl", lambda: (inside(), rot), tol=0.008)
        goal_y = household.PULLED_Y
        yield Phase("pull the bowl", lambda: (inside() - np.array([0.0, 0.06, 0.0]), rot), contact=True,
                    max_steps=80, done=lambda: self._xy("bowl")[1] <= goal_y)
        yield self._up("out of the bowl", rot)

    def _grasp(self, rot: np.ndarray) -> Iterator[Phase]:
        grasp = self._site("cup_grasp") + 0.02 * UP  # c: the fingertips 2 cm below the rim, where the cup stands now
        yield self.fixed("above the cup", grasp + 0.12 * UP, rot, tol=0.004, gripper=True, max_steps=self.MOVE)
        yield self.fixed("down to the grasp", grasp, rot, tol=0.006, gripper=True)
        yield Phase("close", lambda: self.kin.pose(), max_steps=5, hold=2, gripper=False, done=lambda: False)
        yield self._up("lift the cup", rot, max_steps=40)

    def _pour_and_drop(self) -> Iterator[Phase]:
        pos, rot0 = self.kin.pose()  # d: targets are mouth positions, as in the Pouring script
        offset = rot0.T @ (self._site("cup_mouth") - pos)
        tilt_axis = np.array([1.0, 0.0, 0.0])  # the mouth turns toward the user (-y)

        def pose(mouth: np.ndarray, angle: float) -> Pose:
            r = rot_axis(tilt_axis, angle) @ rot0
            return mouth - r @ offset, r

        if not self._done("d"):
            bowl = self._site("bowl")  # where the bowl is when the pour begins, kept if the hand nudges it
            yield Phase("cup over the bowl", lambda: pose(bowl + 0.20 * UP, 0.0), max_steps=self.MOVE)
            yield Phase("pour", lambda: pose(bowl + household.POUR_AT, household.POUR_TO), max_steps=120,
                        done=lambda: self._done("d"))
            yield Phase("set upright", lambda: pose(bowl + 0.20 * UP, 0.0), max_steps=self.MOVE)
        bin_top = self._site("bin")  # e
        yield Phase("over the bin", lambda: pose(bin_top + 0.10 * UP, 0.0), max_steps=self.MOVE)
        yield Phase("let go", lambda: self.kin.pose(), max_steps=30, hold=2, gripper=True,
                    done=lambda: self._done("e"))


SCRIPTS: dict[str, type[Script]] = {
    "opening": OpeningScript, "pouring": PouringScript, "pushing": PushingScript, "reaching": ReachingScript,
    "scooping": ScoopingScript, "household": HouseholdScript,
}
