"""The safety envelope: the limits a joint-velocity command passes before it reaches an arm, for many commands at once.

One configuration (:class:`EnvelopeConfig`) and one implementation (:class:`Envelope`) serve every stage that
moves an arm: teleoperation's safety layer (``ula.teleop.safety``, one command at a time, with the backend's
measured hand position and Jacobian) and a task env's own step with ``envelope`` on (pre-training, rollouts,
demonstrations, evaluation and the simulated human's look-ahead; the hand and Jacobian from MuJoCo,
``PandaTaskEnv.hand_kinematics``, or without a model from the DH table, :func:`ula.envs.robot.fingertip_kinematics`). The limits, applied in this order to each row:

1. **Non-finite** command, state or Jacobian (NaN, inf): stop (all zeros).
2. **Velocity**: each joint clipped to ``max_joint_speed`` and never above the arm's speed limit.
3. **Workspace**: the fingertip centre must stay in an axis-aligned box (robot base frame). Its Cartesian
   velocity toward each wall is held to the wall's distance / ``wall_time_s`` (a damper: the hand slows down as it
   nears a wall), and outside the box a moving command must take it back in within one period; what exceeds that
   is removed (damped least squares on the position Jacobian, :func:`ula.envs.robot.damped_least_squares`).
   Given the joints' velocities, "the hand" is where it will coast to under them (``servo_lag_s``): the stopping
   point stays in the box, not only the hand.
4. **Acceleration**: the change from the previous command is at most ``qdd_max * accel_scale * dt`` per joint.
5. **Position**: joints slow down linearly inside ``position_margin`` of a limit and never cross it
   (:func:`ula.envs.robot.guard_velocities` bounds the motion within one period by the room left).
6. **Workspace, last word**: steps 4-5 act per joint and may bend the direction back out of the box. What of
   the predicted Cartesian velocity leaves it (or goes further out) is removed exactly: the least joint change
   that sets those axes' velocities to what the box allows (a hair inward, :data:`BOX_INWARD`), within the speed
   and position limits. Anything still outward after that is scaled away with the whole command. (A uniform
   scaling alone stops the arm outright on the box's wall: at the floor, a push along the table with the
   slightest downward part would give no motion at all.)

Where limits conflict, position and workspace win over acceleration: braking harder is safer than hitting a limit.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

from ula.envs import robot
from ula.errors import ConfigError
from ula.settings import NonNegativeFloat, PositiveFloat, settings

BOX_INWARD = 1e-8
"""m/s toward the inside of the workspace box that step 6 aims the velocity of an offending axis at, rather than
exactly at its wall (1 nm per 0.1 s), so that rounding cannot leave it pointing out."""

LIMITS = ("nonfinite", "velocity", "workspace", "acceleration", "position")
"""The limits' names, in the order of the columns :meth:`Envelope.filter` reports."""


def _apply(jac: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """(n, 3) hand velocities J qd of (n, 3, 7) Jacobians and (n, 7) joint velocities, summed along each row's own
    last axis: a row's bits do not depend on the batch (a batched product's kernel may), so the look-ahead's rows
    are the env's."""
    return (jac * qd[:, None, :]).sum(axis=-1)


def _least_change(jac: np.ndarray, dv: np.ndarray, damping_sq: float) -> np.ndarray:
    """Per row, J^T (J J^T + d I)^-1 dv for (n, 3, 7) Jacobians and (n, 3) velocity changes (damped least squares,
    :func:`ula.envs.robot.damped_least_squares`, for a batch): products summed along each row's own last axis and one
    LAPACK solve per row, so that each row is the same in any batch."""
    m = (jac[:, :, None, :] * jac[:, None, :, :]).sum(axis=-1) + damping_sq * np.eye(3)
    x = np.linalg.solve(m, dv[..., None])[..., 0]
    return (jac.transpose(0, 2, 1) * x[:, None, :]).sum(axis=-1)


@settings
class EnvelopeConfig:
    """The envelope's limits (Panda figures from ``ula.envs.robot``)."""

    max_joint_speed: PositiveFloat = 1.0
    """Per-joint speed cap, rad/s (each joint also stays under its ``QD_MAX``)."""
    accel_scale: Annotated[float, Field(gt=0, le=1)] = 1.0
    """Fraction of the arm's acceleration limits (rad/s^2; the Panda's ``QDD_MAX``) allowed between commands."""
    position_margin: NonNegativeFloat = 0.05
    """Distance to a joint limit inside which motion toward the limit slows down linearly, rad."""
    workspace_min: tuple[float, float, float] = robot.WORKSPACE_MIN
    """Lower corner of the fingertip centre's box, m (robot base frame; the table top is z = 0)."""
    workspace_max: tuple[float, float, float] = robot.WORKSPACE_MAX
    """Upper corner of the fingertip centre's box, m."""
    servo_lag_s: NonNegativeFloat = 0.1
    """How late the arm's motion follows its command, s (the simulated servo: kv / kp = 0.1 s). A joint moving
    at qd' under a command qd goes on to travel qd' lag + qd dt before it would come to rest, so the workspace step
    keeps that stopping point in the box (given the joints' velocities) rather than where the command alone leads:
    bounded by the command alone, the lagging hand coasts past the wall."""

    wall_time_s: PositiveFloat = 0.3
    """The workspace's velocity damper, s: the hand moves toward a wall at most at its distance / ``wall_time_s``
    (never faster than reaching it within one period), so it slows down as it nears the wall and a lagging servo
    does not carry it through. Where something pushed it out (a contact, a joint at its torque limit), a moving
    command takes it back within one period; a zero command still stops the arm where it is."""

    def __post_init__(self) -> None:
        if not np.all(np.less(self.workspace_min, self.workspace_max)):
            raise ConfigError(f"safety workspace box is empty: {self.workspace_min} .. {self.workspace_max}")


class Envelope:
    """The limits of one configuration and one arm, applied to (n, 7) commands at once (stateless: the previous
    commands, which the acceleration limit is measured from, are an argument).

    Args:
        config: the limits.
        limits: the arm's joint limits (the Panda's by default; a real arm's backend may name the tightest of
            several, ``ula.envs.robot.tightest``).
    """

    def __init__(self, config: EnvelopeConfig | None = None, limits: robot.JointLimits = robot.PANDA) -> None:
        self.config = config or EnvelopeConfig()
        self.limits = limits
        self.qd_limit = np.minimum(np.full(robot.N_JOINTS, self.config.max_joint_speed), limits.qd_max)
        self.qdd_limit = limits.qdd_max * self.config.accel_scale
        self.box_lo = np.asarray(self.config.workspace_min, dtype=np.float64)
        self.box_hi = np.asarray(self.config.workspace_max, dtype=np.float64)

    def filter(self, qd: np.ndarray, q: np.ndarray, prev: np.ndarray, dt: float, ee: np.ndarray | None = None,
               jac: np.ndarray | None = None, moving: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Make n commands safe.

        Args:
            qd: (n, 7) commanded joint velocities, rad/s (any other shape: every row a stop).
            q: (n, 7) measured joint positions, rad.
            prev: (n, 7) each row's previous command, rad/s (zeros after a stop).
            dt: time until the next command, s.
            ee: (n, 3) fingertip centres, m (None: from ``q`` by the DH table).
            jac: (n, 3, 7) their position Jacobians, m/rad (None: from ``q`` by the DH table).
            moving: (n, 7) the joints' measured velocities, rad/s (None: at rest): the workspace step keeps the hand's
                stopping point in the box, their coast over ``servo_lag_s`` included.

        Returns:
            (n, 7) joint velocities to send, rad/s, and (n, 5) whether each of :data:`LIMITS` changed each row.
        """
        q = np.asarray(q, dtype=np.float64)
        n = len(q)
        acted = np.zeros((n, len(LIMITS)), dtype=bool)
        qd = np.asarray(qd, dtype=np.float64)
        if qd.shape != (n, robot.N_JOINTS) or q.shape != (n, robot.N_JOINTS) or not (np.isfinite(dt) and dt > 0):
            acted[:, 0] = True
            return np.zeros((n, robot.N_JOINTS)), acted
        if ee is None or jac is None:
            ee, jac = robot.fingertip_kinematics(np.nan_to_num(q))
        ee, jac = np.asarray(ee, dtype=np.float64), np.asarray(jac, dtype=np.float64)
        prev = np.asarray(prev, dtype=np.float64)
        moving = np.zeros_like(q) if moving is None else np.asarray(moving, dtype=np.float64)
        # A sum is finite only if every term is (a huge finite row overflowing to inf is stopped too: harmless).
        with np.errstate(over="ignore", invalid="ignore"):
            finite = np.isfinite(qd.sum(1) + q.sum(1) + ee.sum(1) + jac.sum((1, 2)) + prev.sum(1) + moving.sum(1))
        acted[:, 0] = ~finite
        if not finite.all():  # computed on zeros (no invalid-value warnings), stopped at the end
            qd, q, prev, moving = (np.where(finite[:, None], x, 0.0) for x in (qd, q, prev, moving))
            ee = np.where(finite[:, None], ee, self.box_lo + (self.box_hi - self.box_lo) / 2)
            jac = np.where(finite[:, None, None], jac, 0.0)
        if self.config.servo_lag_s > 0 and moving.any():  # where the hand coasts to under the present motion
            ee = ee + _apply(jac, moving) * self.config.servo_lag_s
        out = qd.copy()
        busy = finite & qd.any(axis=1) & ~self._untouched(qd, q, prev, dt, ee, jac)
        if busy.any():
            out[busy], acted[busy, 1:] = self._limit(qd[busy], q[busy], prev[busy], dt, ee[busy], jac[busy])
        out[~finite] = 0.0
        return out, acted

    def _untouched(self, qd: np.ndarray, q: np.ndarray, prev: np.ndarray, dt: float, ee: np.ndarray,
                   jac: np.ndarray) -> np.ndarray:
        """Rows that no limit would change (each of :meth:`_limit`'s tests, passed by the command itself): they are
        sent as they are, without the steps' arithmetic (most commands, far from every limit)."""
        lim, room = self.qd_limit, self.qdd_limit * dt
        up, down = self._margins(q)  # the margin's slow-down, the speed cap and robot.guard_velocities' room
        up = np.minimum(up, np.minimum(lim, np.maximum(self.limits.q_max - q, 0.0) / dt))
        down = np.minimum(down, np.minimum(lim, np.maximum(q - self.limits.q_min, 0.0) / dt))
        lo, hi = self._box_velocity(ee, dt)
        v = _apply(jac, qd)
        return (((qd >= np.maximum(-down, prev - room)) & (qd <= np.minimum(up, prev + room))).all(axis=1)
                & ((v >= lo) & (v <= hi)).all(axis=1) & (self._box_scale(v, lo, hi) >= 1.0))

    def _limit(self, qd: np.ndarray, q: np.ndarray, prev: np.ndarray, dt: float, ee: np.ndarray, jac: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Steps 2-6 on finite rows; the commands and whether each of the limits but the first acted."""
        acted = np.zeros((len(q), len(LIMITS) - 1), dtype=bool)
        lim = self.qd_limit
        out = np.minimum(np.maximum(qd, -lim), lim)
        acted[:, 0] = np.any(out != qd, axis=1)
        # 3. Workspace: remove the Cartesian velocity that would leave the box within dt.
        lo, hi = self._box_velocity(ee, dt)
        v = _apply(jac, out)
        v_ok = np.minimum(np.maximum(v, lo), hi)
        fix = np.abs(v - v_ok).max(axis=1) > 1e-12
        if fix.any():
            out[fix] = np.clip(out[fix] + _least_change(jac[fix], (v_ok - v)[fix], 1e-4), -lim, lim)
            acted[fix, 1] = True
        # 4. Acceleration between successive commands.
        room = self.qdd_limit * dt
        ramped = np.minimum(np.maximum(out, prev - room), prev + room)
        acted[:, 2] = np.any(ramped != out, axis=1)
        out = ramped
        # 5. Position: slow down inside the margin, never cross the limit.
        up, down = self._margins(q)
        guarded = robot.guard_velocities(np.minimum(np.maximum(out, -down), up), q, dt, lim, self.limits)
        acted[:, 3] = np.any(guarded != out, axis=1)
        out = guarded
        # 6. Last word: remove what steps 4-5 bent out of the box, then scale away any remainder.
        v = _apply(jac, out)
        for i in np.flatnonzero(np.any((v < lo) | (v > hi), axis=1)):
            out[i] = self._off_the_walls(out[i], q[i], jac[i], lo[i], hi[i], dt, down[i], up[i])
            acted[i, 1] = True
        alpha = self._box_scale(_apply(jac, out), lo, hi)
        scaled = alpha < 1.0
        out[scaled] *= alpha[scaled, None]
        acted[scaled, 1] = True
        return out, acted

    def _margins(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 7) speed bounds toward each joint's upper and lower limit: the cap, falling linearly to zero inside
        ``position_margin`` of the limit."""
        lim, m = self.qd_limit, self.config.position_margin
        if m <= 0:
            return np.broadcast_to(lim, q.shape), np.broadcast_to(lim, q.shape)
        return (lim * np.clip((self.limits.q_max - q) / m, 0.0, 1.0),
                lim * np.clip((q - self.limits.q_min) / m, 0.0, 1.0))

    def _box_velocity(self, ee: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (m/s per axis) of the hand's velocity: toward each wall at most its distance / ``wall_time_s``
        (the damper, never stricter than reaching the wall in one period ``dt``), so that the hand slows down as it
        nears the wall instead of arriving at speed; outside, back in within one period."""
        tau = max(self.config.wall_time_s, dt)
        to_lo, to_hi = self.box_lo - ee, self.box_hi - ee  # > 0 / < 0: outside, beyond that wall
        return (np.where(to_lo > 0, to_lo / dt, to_lo / tau), np.where(to_hi < 0, to_hi / dt, to_hi / tau))

    def _off_the_walls(self, out: np.ndarray, q: np.ndarray, jac: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                       dt: float, down: np.ndarray, up: np.ndarray) -> np.ndarray:
        """Step 6's removal for one row: the least change of the joints still free that sets each offending axis's
        velocity a hair inside what the box allows; a joint that the speed or position limits then hold back is
        left out of the next try (three at most)."""
        free = np.ones(robot.N_JOINTS, dtype=bool)
        for _ in range(3):
            v = jac @ out
            bad = (v < lo) | (v > hi)
            if not bad.any() or not free.any():
                break
            target = np.where(v < lo, lo + BOX_INWARD, hi - BOX_INWARD)[bad]
            wanted = out.copy()
            wanted[free] += robot.damped_least_squares(jac[bad][:, free], target - v[bad], 1e-12)
            allowed = robot.guard_velocity(np.clip(wanted, -down, up), q, dt, self.qd_limit, self.limits)
            free &= allowed == wanted
            out = allowed
        return out

    @staticmethod
    def _box_scale(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Per row, the largest alpha in [0, 1] with alpha v within the bounds of :meth:`_box_velocity`, or, where a
        bound asks for motion back in, at least not further out."""
        lo, hi = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(v < lo, lo / v, np.where(v > hi, hi / v, 1.0))
        return np.maximum(0.0, scale.min(axis=1))

    def in_box(self, ee: np.ndarray) -> bool:
        """Whether a fingertip centre (m) is inside the workspace box."""
        return bool(np.all(ee >= self.box_lo) and np.all(ee <= self.box_hi))
