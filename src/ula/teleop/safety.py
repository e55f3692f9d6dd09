"""The safety layer every joint-velocity command passes on its way to a robot, simulated or real.

:class:`SafetyLayer` turns any command (decoder output, end-effector controller, a bug) into one that keeps
the arm inside its limits, applied in this order on every command sent (the loop sends several per decision,
see ``ula.teleop.loop``):

1. **Non-finite** command or state (NaN, inf): stop (all zeros).
2. **Velocity**: each joint clipped to ``max_joint_speed`` and never above the arm's speed limit.
3. **Workspace**: the end-effector (site "ee") must stay in an axis-aligned box (robot base frame). The part of
   its Cartesian velocity that would leave the box within one command period is removed (damped least squares
   on the position Jacobian); outside the box only motion back inside is allowed.
4. **Acceleration**: the change from the previous command is at most ``qdd_max * accel_scale * dt`` per joint.
5. **Position**: joints slow down linearly inside ``position_margin`` of a limit and never cross it
   (``ula.envs.robot.guard_velocity`` bounds the motion within one period by the room left).
6. **Workspace, last word**: steps 4-5 act per joint and may bend the direction back out of the box. What of
   the predicted Cartesian velocity leaves it (or goes further out) is removed exactly: the least joint change
   that sets those axes' velocities to what the box allows (a hair inward, :data:`BOX_INWARD`), within the
   speed and position limits. Anything still outward after that is scaled away with the whole command. (A
   uniform scaling alone stops the arm outright on the box's wall: at the floor, a push along the table with
   the slightest downward part would give no motion at all.)

The arm's limits (``ula.envs.robot.JointLimits``) are the Panda's unless the backend names others: a real arm
that may be an FR3 uses the tightest of both (``RobotBackend.limits``).

Where limits conflict, position and workspace win over acceleration: braking harder is safer than hitting a
limit. A stop (:meth:`SafetyLayer.stop`, used by the stop button and the watchdog) is immediate, never ramped:
the simulator's servo, or a real arm's own controller, brakes.

:class:`Watchdog` decides whether input may move the arm at all: it trips when the device disconnects or its
latest reading is older than ``watchdog_timeout_s``, and re-arms only once the device is back *and* its stick has
been seen released (so a pad plugged back in with the stick pushed does not jerk the arm).
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

from ula.envs import arm, robot
from ula.errors import ConfigError
from ula.settings import NonNegativeFloat, PositiveFloat, settings
from ula.teleop.devices import InputSample

BOX_INWARD = 1e-8
"""m/s toward the inside of the workspace box that step 6 aims the velocity of an offending axis at, rather than
exactly at its wall (1 nm per 0.1 s), so that rounding cannot leave it pointing out."""


@settings
class SafetyConfig:
    """Limits of the safety layer (Panda figures from ``ula.envs.robot``)."""

    max_joint_speed: PositiveFloat = 1.0
    """Per-joint speed cap, rad/s (each joint also stays under its ``QD_MAX``)."""
    accel_scale: Annotated[float, Field(gt=0, le=1)] = 1.0
    """Fraction of the arm's acceleration limits (rad/s^2; the Panda's ``QDD_MAX``) allowed between commands."""
    position_margin: NonNegativeFloat = 0.05
    """Distance to a joint limit inside which motion toward the limit slows down linearly, rad."""
    workspace_min: tuple[float, float, float] = robot.WORKSPACE_MIN
    """Lower corner of the end-effector box, m (robot base frame; the table top is z = 0)."""
    workspace_max: tuple[float, float, float] = robot.WORKSPACE_MAX
    """Upper corner of the end-effector box, m."""
    watchdog_timeout_s: PositiveFloat = 0.25
    """Input older than this stops the arm, s (2.5 control periods at 10 Hz)."""

    def __post_init__(self) -> None:
        if not np.all(np.less(self.workspace_min, self.workspace_max)):
            raise ConfigError(f"safety workspace box is empty: {self.workspace_min} .. {self.workspace_max}")


class SafetyLayer:
    """Stateful command filter (it remembers the last command for the acceleration limit).

    Args:
        config: the limits.
        limits: the arm's joint limits (the Panda's by default; a backend's ``limits``).
    """

    def __init__(self, config: SafetyConfig | None = None, limits: robot.JointLimits = robot.PANDA) -> None:
        self.config = config or SafetyConfig()
        self.limits = limits
        self.qd_limit = np.minimum(np.full(robot.N_JOINTS, self.config.max_joint_speed), limits.qd_max)
        self.qdd_limit = limits.qdd_max * self.config.accel_scale
        self.box_lo = np.asarray(self.config.workspace_min, dtype=np.float64)
        self.box_hi = np.asarray(self.config.workspace_max, dtype=np.float64)
        self.prev = np.zeros(robot.N_JOINTS)

    def stop(self) -> np.ndarray:
        """Command zero velocity now (stop button, watchdog); the next command ramps up from rest."""
        self.prev = np.zeros(robot.N_JOINTS)
        return self.prev.copy()

    def filter(self, qd: np.ndarray, q: np.ndarray, ee: np.ndarray, jac_pos: np.ndarray, dt: float
               ) -> tuple[np.ndarray, tuple[str, ...]]:
        """Make one command safe.

        Args:
            qd: (7,) commanded joint velocities, rad/s.
            q: (7,) measured joint positions, rad.
            ee: (3,) end-effector position, m (base frame).
            jac_pos: (3, 7) position Jacobian of the end-effector, m/rad.
            dt: time until the next command, s.

        Returns:
            (7,) joint velocities to send, rad/s, and the names of the limits that changed the command.
        """
        qd = np.asarray(qd, dtype=np.float64).reshape(-1)
        q = np.asarray(q, dtype=np.float64)
        ee = np.asarray(ee, dtype=np.float64)
        jac_pos = np.asarray(jac_pos, dtype=np.float64)
        finite = (qd.shape == (robot.N_JOINTS,) and np.isfinite(qd).all() and np.isfinite(q).all()
                  and np.isfinite(ee).all() and np.isfinite(jac_pos).all() and np.isfinite(dt) and dt > 0)
        if not finite:
            return self.stop(), ("nonfinite",)
        acted: list[str] = []
        lim = self.qd_limit
        out = np.clip(qd, -lim, lim)
        if not np.array_equal(out, qd):
            acted.append("velocity")
        # Workspace: remove the Cartesian velocity that would leave the box within dt.
        v = jac_pos @ out
        v_ok = np.clip(v, *self._box_velocity(ee, dt))
        if np.abs(v - v_ok).max() > 1e-12:
            out = np.clip(out + arm.damped_least_squares(jac_pos, v_ok - v, 1e-4), -lim, lim)
            acted.append("workspace")
        # Acceleration between successive commands.
        step = self.qdd_limit * dt
        ramped = np.clip(out, self.prev - step, self.prev + step)
        if not np.array_equal(ramped, out):
            acted.append("acceleration")
        out = ramped
        # Position: slow down inside the margin, never cross the limit.
        m = self.config.position_margin
        up = lim * np.clip((self.limits.q_max - q) / m, 0.0, 1.0) if m > 0 else lim
        down = lim * np.clip((q - self.limits.q_min) / m, 0.0, 1.0) if m > 0 else lim
        guarded = robot.guard_velocity(np.clip(out, -down, up), q, dt, lim, self.limits)
        if not np.array_equal(guarded, out):
            acted.append("position")
        out = guarded
        # Last word: remove what steps 4-5 bent out of the box, then scale away any remainder.
        out = self._off_the_walls(out, q, ee, jac_pos, dt, down, up, acted)
        alpha = self._box_scale(jac_pos @ out, ee, dt)
        if alpha < 1.0:
            out = out * alpha
            if "workspace" not in acted:
                acted.append("workspace")
        self.prev = out.copy()
        return out, tuple(acted)

    def _box_velocity(self, ee: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (m/s per axis) of the hand's velocity that keeps it in the box over ``dt``, or from going further
        out where it is outside (then only motion back in)."""
        return np.minimum((self.box_lo - ee) / dt, 0.0), np.maximum((self.box_hi - ee) / dt, 0.0)

    def _off_the_walls(self, out: np.ndarray, q: np.ndarray, ee: np.ndarray, jac_pos: np.ndarray, dt: float,
                       down: np.ndarray, up: np.ndarray, acted: list[str]) -> np.ndarray:
        """Step 6's removal: the least change of the joints still free that sets each offending axis's velocity
        a hair inside what the box allows; a joint that the speed or position limits then hold back is left out
        of the next try (three at most)."""
        lo, hi = self._box_velocity(ee, dt)
        free = np.ones(robot.N_JOINTS, dtype=bool)
        for _ in range(3):
            v = jac_pos @ out
            bad = (v < lo) | (v > hi)
            if not bad.any() or not free.any():
                break
            rows = jac_pos[bad][:, free]
            target = np.where(v < lo, lo + BOX_INWARD, hi - BOX_INWARD)[bad]
            wanted = out.copy()
            wanted[free] += arm.damped_least_squares(rows, target - v[bad], 1e-12)
            allowed = robot.guard_velocity(np.clip(wanted, -down, up), q, dt, self.qd_limit, self.limits)
            free &= allowed == wanted
            out = allowed
            if "workspace" not in acted:
                acted.append("workspace")
        return out

    def _box_scale(self, v: np.ndarray, ee: np.ndarray, dt: float) -> float:
        """Largest alpha in [0, 1] with ee + alpha v dt inside the box, or not further outside."""
        alpha = 1.0
        for i in range(3):
            if v[i] > 0:
                room = max(self.box_hi[i] - ee[i], 0.0)
                alpha = min(alpha, room / (v[i] * dt))
            elif v[i] < 0:
                room = max(ee[i] - self.box_lo[i], 0.0)
                alpha = min(alpha, room / (-v[i] * dt))
        return max(0.0, alpha)

    def in_box(self, ee: np.ndarray) -> bool:
        """Whether an end-effector position (m) is inside the workspace box."""
        return bool(np.all(ee >= self.box_lo) and np.all(ee <= self.box_hi))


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
