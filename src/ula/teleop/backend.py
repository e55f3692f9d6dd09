"""Robot backends: what the control loop talks to. The simulator is one; a real arm is another
(:mod:`ula.teleop.franka`).

A backend reports the robot's state, takes joint-velocity commands (already passed through the safety layer)
and gripper commands, and lets time pass: the simulator steps its physics for the requested time, a real arm's
backend only checks on its own controller. Everything else in ``ula.teleop`` (devices, mappings, the safety
layer, logs, viewers) is the same for both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from ula.envs import PandaTaskEnv, robot
from ula.envs.arm import ArmKinematics


@dataclass(frozen=True)
class RobotState:
    """A snapshot of the robot and its task.

    Attributes:
        time: robot clock, s (simulation time for the simulator).
        q: (7,) joint positions, rad.
        qd: (7,) measured joint velocities, rad/s.
        ee: (3,) end-effector (site "ee") position, m, robot base frame.
        ee_rot: (3, 3) end-effector orientation (columns: its axes in the base frame).
        jac: (6, 7) end-effector Jacobian (rows: linear m/rad, then angular rad/rad).
        obs: (n_obs,) the task observation s = (s_R, s_O) a decoder is conditioned on.
        gripper_open: whether the gripper is commanded open.
        info: the task env's ``info()`` (e.g. Household's ``subtasks`` and ``success``); empty from a backend
            that does not see the objects (a real arm).
    """

    time: float
    q: np.ndarray
    qd: np.ndarray
    ee: np.ndarray
    ee_rot: np.ndarray
    jac: np.ndarray
    obs: np.ndarray
    gripper_open: bool
    info: dict[str, Any] = field(default_factory=dict)


class RobotBackend:
    """Interface of a robot the loop can drive. Subclasses implement every method."""

    #: Identifier of the task (Gymnasium id), checked against decoders.
    env_id: str = ""
    #: Joint limits the safety layer keeps every command inside (the Panda's; a real arm may name tighter ones).
    limits: robot.JointLimits = robot.PANDA

    def state(self) -> RobotState:
        """The current state."""
        raise NotImplementedError

    def send(self, qd: np.ndarray) -> None:
        """Command joint velocities (7,) rad/s, held until the next command; they are already safe."""
        raise NotImplementedError

    def stop(self) -> None:
        """Bring the arm to rest now and hold where it is (stop button, watchdog)."""
        raise NotImplementedError

    def set_gripper(self, open_: bool) -> None:
        """Command the gripper open (True) or closed (False)."""
        raise NotImplementedError

    def advance(self, dt: float) -> None:
        """Let ``dt`` seconds of robot time pass under the current command."""
        raise NotImplementedError

    def reset(self) -> None:
        """Return the scene to its initial state (a real arm: move home, at the backend's own pace)."""
        raise NotImplementedError

    def close(self) -> None:
        """Stop the robot and release it."""


class SimBackend(RobotBackend):
    """The MuJoCo simulator of a ula task environment.

    Args:
        env: the task environment (unwrapped ``PandaTaskEnv``); the backend steps its model and data directly.
        reset_options: options of ``env.reset`` used at start and on every reset (e.g. ``{"opening": 0.12}``).
        seed: seed of every reset: a reset (the R key, the pad's reset button) brings back the episode's initial
            state, placement included, as it was at the start (None: a new random one each time).
    """

    def __init__(self, env: PandaTaskEnv, reset_options: dict[str, Any] | None = None, seed: int | None = 0) -> None:
        self.env = env
        self.env_id = env.spec.id if env.spec is not None else type(env).__name__
        self.layout = env.layout
        self.model: mujoco.MjModel = env.model
        self.data: mujoco.MjData = env.data
        self.reset_options = dict(reset_options or {})
        self._arm = ArmKinematics(env)
        self._seed = seed
        self.reset()

    @property
    def timestep(self) -> float:
        """Physics timestep, s."""
        return float(self.model.opt.timestep)

    def state(self) -> RobotState:
        arm = self._arm
        ee, ee_rot = arm.pose()
        return RobotState(time=float(self.data.time), q=self.env.joint_positions(),
                          qd=self.data.qvel[arm.dofs].copy(), ee=ee, ee_rot=ee_rot, jac=arm.jacobian(),
                          obs=self.env.observation(), gripper_open=self.env.gripper_open, info=self.env.info())

    def send(self, qd: np.ndarray) -> None:
        self.env.apply_command(qd, safe=True)  # through the safety layer already: the env's envelope is not repeated

    def stop(self) -> None:
        # A command turning zero moves the servo set-point to the joints (ula.envs.robot.Servo, brake on
        # release): the arm brakes at once and holds the current pose.
        self.send(np.zeros(robot.N_JOINTS))

    def set_gripper(self, open_: bool) -> None:
        self.env.set_gripper(open_)
        self.env.apply_command(self.data.ctrl[self.env.arm_ctrl].copy(), safe=True)

    def advance(self, dt: float) -> None:
        n = max(1, round(dt / self.timestep))
        mujoco.mj_step(self.model, self.data, nstep=n)

    def reset(self) -> None:
        self.env.reset(seed=self._seed, options=self.reset_options or None)

    def close(self) -> None:
        self.stop()
