"""The safety layer every joint-velocity command passes on its way to a robot, simulated or real.

:class:`SafetyLayer` turns any command (decoder output, end-effector controller, a bug) into one that keeps the arm
inside its limits, on every command sent (the loop sends several per decision, see ``ula.teleop.loop``): the
safety envelope of ``ula.envs.envelope`` (non-finite input, velocity, workspace, acceleration, position, and the
workspace's last word; the same limits and code as a task env's own step with its envelope on), applied one command
at a time with the backend's measured hand position and Jacobian, remembering the last command for the
acceleration limit.

The arm's limits (``ula.envs.robot.JointLimits``) are the Panda's unless the backend names others: a real arm
that may be an FR3 uses the tightest of both (``RobotBackend.limits``).

A stop (:meth:`SafetyLayer.stop`, used by the stop button and the watchdog) is immediate, never ramped: the
simulator's servo, or a real arm's own controller, brakes.

:class:`Watchdog` decides whether input may move the arm at all: it trips when the device disconnects or its
latest reading is older than ``watchdog_timeout_s``, and re-arms only once the device is back *and* its stick has
been seen released (so a pad plugged back in with the stick pushed does not jerk the arm).
"""

from __future__ import annotations

import numpy as np

from ula.envs import robot
from ula.envs.envelope import LIMITS, Envelope, EnvelopeConfig
from ula.settings import PositiveFloat, settings
from ula.teleop.devices import InputSample


@settings
class SafetyConfig(EnvelopeConfig):
    """Limits of the safety layer: the envelope's (:class:`ula.envs.envelope.EnvelopeConfig`) and the watchdog's."""

    watchdog_timeout_s: PositiveFloat = 0.25
    """Input older than this stops the arm, s (2.5 control periods at 10 Hz)."""


class SafetyLayer:
    """Stateful command filter (it remembers the last command for the acceleration limit).

    Args:
        config: the limits.
        limits: the arm's joint limits (the Panda's by default; a backend's ``limits``).
    """

    def __init__(self, config: SafetyConfig | None = None, limits: robot.JointLimits = robot.PANDA) -> None:
        self.config = config or SafetyConfig()
        self.envelope = Envelope(self.config, limits)
        self.limits = limits
        self.qd_limit = self.envelope.qd_limit
        self.qdd_limit = self.envelope.qdd_limit
        self.box_lo, self.box_hi = self.envelope.box_lo, self.envelope.box_hi
        self.prev = np.zeros(robot.N_JOINTS)

    def stop(self) -> np.ndarray:
        """Command zero velocity now (stop button, watchdog); the next command ramps up from rest."""
        self.prev = np.zeros(robot.N_JOINTS)
        return self.prev.copy()

    def filter(self, qd: np.ndarray, q: np.ndarray, ee: np.ndarray, jac_pos: np.ndarray, dt: float,
               moving: np.ndarray | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
        """Make one command safe.

        Args:
            qd: (7,) commanded joint velocities, rad/s.
            q: (7,) measured joint positions, rad.
            ee: (3,) end-effector position, m (base frame).
            jac_pos: (3, 7) position Jacobian of the end-effector, m/rad.
            dt: time until the next command, s.
            moving: (7,) the joints' measured velocities, rad/s (None: at rest; ``EnvelopeConfig.servo_lag_s``).

        Returns:
            (7,) joint velocities to send, rad/s, and the names of the limits that changed the command.
        """
        qd = np.asarray(qd, dtype=np.float64).reshape(-1)
        q, ee = np.asarray(q, dtype=np.float64), np.asarray(ee, dtype=np.float64)
        jac_pos = np.asarray(jac_pos, dtype=np.float64)
        if qd.shape != (robot.N_JOINTS,) or q.shape != (robot.N_JOINTS,) or ee.shape != (3,) or jac_pos.shape != (
                3, robot.N_JOINTS):
            return self.stop(), ("nonfinite",)
        moving = None if moving is None else np.asarray(moving, dtype=np.float64).reshape(1, -1)
        if moving is not None and moving.shape != (1, robot.N_JOINTS):
            return self.stop(), ("nonfinite",)
        out, acted = self.envelope.filter(qd[None], q[None], self.prev[None], dt, ee[None], jac_pos[None], moving)
        if acted[0, 0]:
            return self.stop(), ("nonfinite",)
        self.prev = out[0].copy()
        return out[0], tuple(name for name, hit in zip(LIMITS, acted[0], strict=True) if hit)

    def in_box(self, ee: np.ndarray) -> bool:
        """Whether an end-effector position (m) is inside the workspace box."""
        return self.envelope.in_box(ee)


class Watchdog:
    """Allows motion only while fresh input arrives from a connected device.

    Args:
        timeout_s: a reading older than this trips the watchdog, s.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.armed = False
        self.reason = "waiting for the stick to be released"

    def disarm(self, reason: str) -> None:
        """Block motion until the stick has been seen released (after a stop, a reset or a mode change)."""
        self.armed = False
        self.reason = reason

    def allows(self, sample: InputSample | None, now: float) -> bool:
        """Whether this reading may move the arm.

        Args:
            sample: the latest reading (None: the device gave nothing).
            now: current time, s (same clock as ``sample.t``).
        """
        if sample is None or not sample.connected:
            self.disarm("device disconnected")
            return False
        if now - sample.t > self.timeout_s:
            self.disarm(f"no input for {now - sample.t:.2f} s")
            return False
        if not self.armed and not np.any(sample.u):
            self.armed, self.reason = True, ""
        return self.armed
