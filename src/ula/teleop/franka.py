"""A real Franka Panda or FR3 as a teleoperation backend, through franky (``pip install 'ula[franka]'``).

This is the only module that imports ``franky``; its call surface is :class:`FrankaBackend`'s methods. The
driver has been run against franky-sim (a simulator speaking libfranka's network protocol), never against a
real arm: see docs/teleop.md, "A real arm".

**Robot-side watchdog.** Every command is a franky joint-velocity motion that holds its target for only
``watchdog_ms`` and then brings the joints to rest (franky's time-optimal planner, at the robot's acceleration
and jerk limits scaled by ``dynamics_factor``). The loop sends a new command every inner step, which replaces
the running motion before it ends. The motion runs in libfranka's control thread at 1 kHz, not in the Python
loop and not in a viewer, so when commands stop arriving (the loop stalls, a viewer hangs it) the arm stops
by itself; if the whole process dies (a native viewer crash takes it down), the robot's controller misses
libfranka's packets and stops the arm with its own communication reflex.

**Observation.** The robot measures its joints, not the task's objects. The task observation ``obs`` that
decoders are conditioned on is the measured joints followed by the object states of the scene as it is after
reset (its seed and reset options), held fixed: a decoder sees the objects where the scene puts them at the
start, whatever happens to the real ones. End-effector pose and Jacobian come from ula's own model of the
arm at the measured joints, the same model the safety layer's workspace box and the decoders were made with;
on connecting, it is checked against the robot's own end-effector pose.
"""

from __future__ import annotations

import importlib
from typing import Annotated, Any

import mujoco
import numpy as np
from pydantic import Field

from ula.envs import PandaTaskEnv, robot
from ula.envs.arm import ArmKinematics
from ula.errors import ConfigError, MissingExtraError, RobotError
from ula.settings import NonNegativeFloat, PositiveFloat, settings
from ula.teleop.backend import RobotBackend, RobotState

#: Greatest distance allowed between the robot's end-effector point and ula's model of it (site "ee"), m.
TCP_TOLERANCE = 0.005


@settings
class FrankaConfig:
    """Connection and motion settings of a real arm."""

    host: str = "172.16.0.2"
    """Address of the robot's control (FCI) interface."""
    watchdog_ms: Annotated[int, Field(ge=20, le=1000)] = 100
    """How long a command is held before the robot brakes to rest unless a new one extends it, ms."""
    dynamics_factor: Annotated[float, Field(gt=0, le=1)] = 0.3
    """Fraction of the robot's velocity, acceleration and jerk limits franky plans every motion with (braking
    on the watchdog included)."""
    home_dynamics_factor: Annotated[float, Field(gt=0, le=0.5)] = 0.1
    """Fraction of those limits for the move home on reset."""
    torque_threshold: PositiveFloat = 20.0
    """Joint torque beyond which the robot's collision reflex stops it, N m (all joints)."""
    force_threshold: PositiveFloat = 30.0
    """End-effector force beyond which the collision reflex stops it, N."""
    gripper: bool = True
    """Drive a Franka Hand through franky's Gripper."""
    gripper_speed: PositiveFloat = 0.05
    """Finger speed, m/s."""
    grasp_force: NonNegativeFloat = 20.0
    """Force of a grasp (the gripper closing), N."""
    realtime_kernel: bool = True
    """Refuse to connect without a real-time kernel (libfranka's default); False only for simulators."""


def _franky() -> Any:
    try:
        return importlib.import_module("franky")
    except ImportError:
        raise MissingExtraError("the Franka backend needs franky: pip install 'ula[franka]'") from None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class FrankaBackend(RobotBackend):
    """A Franka Panda or FR3 driven by joint-velocity motions with a robot-side watchdog (module docstring).

    Connecting does not move the arm; :meth:`reset` moves it to the scene's start, slowly.

    Args:
        env: the task environment (unwrapped); its model mirrors the measured arm (viewer, kinematics) and its
            reset gives the start pose and the fixed object states.
        config: connection and motion settings.
        reset_options: options of ``env.reset`` (as :class:`ula.teleop.SimBackend`'s).
        seed: seed of the scene's reset.
    """

    #: A real arm may be either model: commands stay inside both.
    limits = robot.tightest(robot.PANDA, robot.FR3)

    def __init__(self, env: PandaTaskEnv, config: FrankaConfig | None = None,
                 reset_options: dict[str, Any] | None = None, seed: int | None = 0) -> None:
        self.config = config or FrankaConfig()
        self.env = env
        self.env_id = env.spec.id if env.spec is not None else type(env).__name__
        self.layout = env.layout
        self.model: mujoco.MjModel = env.model
        self.data: mujoco.MjData = env.data
        self._arm = ArmKinematics(env)
        self._reset_options = dict(reset_options or {})
        self._seed = seed
        self._home = self._scene_start()
        self._franky = _franky()
        self._errors = tuple(v for v in vars(self._franky).values()
                             if isinstance(v, type) and issubclass(v, BaseException))
        self._hold = self._franky.Duration(self.config.watchdog_ms)
        self._gripper_open = env.gripper_open
        rt = self._franky.RealtimeConfig
        self._robot = self._call(self._franky.Robot, self.config.host,
                                 relative_dynamics_factor=self.config.dynamics_factor,
                                 realtime_config=rt.Enforce if self.config.realtime_kernel else rt.Ignore)
        self._gripper = self._call(self._franky.Gripper, self.config.host) if self.config.gripper else None
        self._grip: Any = None  # the gripper command under way (a franky future)
        if self._robot.has_errors:
            raise RobotError(f"franka: the robot at {self.config.host} reports errors "
                             f"({self._robot.state.current_errors}); clear them in Desk and try again")
        self._call(self._robot.set_collision_behavior, [self.config.torque_threshold] * robot.N_JOINTS,
                   [self.config.force_threshold] * 6)
        self._check_tcp()

    @property
    def home(self) -> np.ndarray:
        """(7,) joint positions :meth:`reset` moves to (the scene's start pose), rad."""
        return self._home.copy()

    def _call(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        """Call franky; its errors (reflexes, lost connection, refused commands) become one-line RobotErrors."""
        try:
            return fn(*args, **kwargs)
        except self._errors as exc:
            raise RobotError(f"franka: {type(exc).__name__} from the robot at {self.config.host}: "
                             f"{_one_line(exc)}") from None

    def _scene_start(self) -> np.ndarray:
        """Reset the scene (objects, start pose) and return its start joints, rad; they must be reachable."""
        self.env.reset(seed=self._seed, options=self._reset_options or None)
        self._seed = None
        q = self.env.joint_positions()
        if np.any(q < self.limits.q_min) or np.any(q > self.limits.q_max):
            raise ConfigError(f"the scene's start pose {np.round(q, 3).tolist()} is outside the joint range that "
                              "holds for both the Panda and the FR3; choose another start (--reset q...)")
        self._objects = self.env.data.qpos.copy()
        return q

    def _mirror(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Put the measured joints into the model (objects stay where the scene's reset put them)."""
        self.data.qpos[:] = self._objects
        self.data.qpos[self._arm.qadr] = q
        self.data.qvel[:] = 0.0
        self.data.qvel[self._arm.dofs] = qd
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)

    def _check_tcp(self) -> None:
        """The robot's end-effector point must be ula's fingertip point, or the workspace box is elsewhere."""
        s = self._call(lambda: self._robot.state)
        self._mirror(np.asarray(s.q, dtype=np.float64), np.zeros(robot.N_JOINTS))
        theirs = np.asarray(s.O_T_EE.matrix, dtype=np.float64)[:3, 3]
        ours = self._arm.pose()[0]
        if np.linalg.norm(theirs - ours) > TCP_TOLERANCE:
            raise RobotError(f"franka: the robot's end effector is {np.linalg.norm(theirs - ours) * 100:.1f} cm "
                             "from ula's fingertip point; set the Franka Hand as end effector in Desk")

    def state(self) -> RobotState:
        s = self._call(lambda: self._robot.state)
        q, qd = np.asarray(s.q, dtype=np.float64), np.asarray(s.dq, dtype=np.float64)
        self._mirror(q, qd)
        ee, ee_rot = self._arm.pose()
        return RobotState(time=float(s.time.to_sec()), q=q, qd=qd, ee=ee, ee_rot=ee_rot, jac=self._arm.jacobian(),
                          obs=self.env.observation(), gripper_open=self._gripper_open)

    def send(self, qd: np.ndarray) -> None:
        # The safety layer has filtered the command; the last guard keeps a non-finite or out-of-range value from
        # ever reaching the robot, over the whole time the robot may hold it.
        q = np.asarray(self._call(lambda: self._robot.current_joint_positions), dtype=np.float64)
        safe = robot.guard_velocity(qd, q, self.config.watchdog_ms / 1000.0, self.limits.qd_max, self.limits)
        self._call(self._robot.move, self._franky.JointVelocityMotion(safe, duration=self._hold), asynchronous=True)

    def stop(self) -> None:
        # A stop motion brakes at the robot's limits (times dynamics_factor) and leaves the arm holding its pose.
        # A robot already stopped by a reflex refuses it: it is at rest, so there is nothing left to do.
        if self._robot is None:
            return
        try:
            self._robot.move(self._franky.JointVelocityStopMotion(), asynchronous=True)
        except self._errors:
            pass

    def set_gripper(self, open_: bool) -> None:
        self._gripper_open = bool(open_)
        if self._gripper is None:
            return
        c = self.config
        if open_:
            self._grip = self._call(self._gripper.move_async, self._gripper.max_width, c.gripper_speed)
        else:  # a grasp of any width in (0, max]: it holds whatever is between the fingers
            self._grip = self._call(self._gripper.grasp_async, 0.0, c.gripper_speed, c.grasp_force,
                                    epsilon_inner=0.005, epsilon_outer=self._gripper.max_width)

    def advance(self, dt: float) -> None:
        # Robot time passes by itself (the loop paces to the wall clock); what is left is to surface a reflex
        # or a lost connection from the motion thread, so that the loop ends instead of sending on.
        self._call(self._robot.poll_motion)
        s = self._call(lambda: self._robot.state)
        self._mirror(np.asarray(s.q, dtype=np.float64), np.asarray(s.dq, dtype=np.float64))

    def reset(self) -> None:
        """Move to the scene's start pose in one joint motion at ``home_dynamics_factor`` (blocking)."""
        self._home = self._scene_start()
        self.stop()  # a joint motion may only start once the velocity motion has finished
        self._call(self._robot.join_motion)
        home = self._franky.JointMotion(self._home, relative_dynamics_factor=self.config.home_dynamics_factor)
        self._call(self._robot.move, home)
        self.set_gripper(self.env.gripper_open)
        self.advance(0.0)

    def close(self) -> None:
        if self._robot is None:
            return
        self.stop()
        try:
            self._robot.join_motion(timeout=2.0)
            if self._grip is not None:  # franky's Gripper must not be released with a command under way
                self._grip.wait(timeout=5.0)
        except self._errors:
            pass
        self._robot = self._gripper = self._grip = None
