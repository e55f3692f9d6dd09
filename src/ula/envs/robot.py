"""The Franka Emika Panda: published limits and kinematics, and the command guard every command passes.

All figures are Franka's published data for the Panda arm (joint order 1..7); :data:`FR3` holds the Franka
Research 3's, whose joint ranges differ, for a real arm that may be either (:func:`tightest`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ASSETS = Path(__file__).parent / "assets"
PANDA_XML = ASSETS / "panda.xml"

N_JOINTS = 7
JOINT_NAMES = tuple(f"joint{i}" for i in range(1, N_JOINTS + 1))

# Joint position limits (rad).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
# Joint velocity limits (rad/s) and acceleration limits (rad/s^2).
QD_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
QDD_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
# Joint torque limits (N m).
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])

# Franka Research 3 (its datasheet's joint space limits): same kinematics as the Panda, other ranges and rates.
FR3_Q_MIN = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
FR3_Q_MAX = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])
FR3_QD_MAX = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])
FR3_QDD_MAX = np.full(7, 10.0)

# Modified (Craig) DH parameters, one row per joint: a_{i-1} (m), d_i (m), alpha_{i-1} (rad).
DH_A = np.array([0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088])
DH_D = np.array([0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0])
DH_ALPHA = np.array([0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2])
FLANGE_D = 0.107  # m along z7
FINGERTIP_OFFSET = 0.1034  # m beyond the flange, centre between the fingertips

# The box the teleop safety layer keeps the fingertip centre in (robot base frame, m; the table top is z = 0), and
# how far the fingertips reach below that centre.
WORKSPACE_MIN = (0.15, -0.6, 0.03)
WORKSPACE_MAX = (0.9, 0.6, 0.8)
FINGERTIP_BELOW_EE = 0.005

# Ready pose: fingertips at (0.42, 0, 0.20) m, hand pointing down, fingers spread along the base's y axis.
HOME_Q = np.array([0.0, -0.171, 0.0, -2.637, 0.0, 2.466, np.pi / 4])

GRIPPER_OPEN = 0.04  # m per finger
GRIPPER_CLOSED = 0.0


@dataclass(frozen=True)
class JointLimits:
    """Joint limits of one arm, (7,) each, joint order 1..7."""

    q_min: np.ndarray
    """Lower position limits, rad."""
    q_max: np.ndarray
    """Upper position limits, rad."""
    qd_max: np.ndarray
    """Speed limits, rad/s."""
    qdd_max: np.ndarray
    """Acceleration limits, rad/s^2."""


PANDA = JointLimits(Q_MIN, Q_MAX, QD_MAX, QDD_MAX)
FR3 = JointLimits(FR3_Q_MIN, FR3_Q_MAX, FR3_QD_MAX, FR3_QDD_MAX)


def tightest(*limits: JointLimits) -> JointLimits:
    """Limits that hold for every one of ``limits``: an arm that may be a Panda or an FR3 stays inside both."""
    return JointLimits(q_min=np.max([lim.q_min for lim in limits], axis=0),
                       q_max=np.min([lim.q_max for lim in limits], axis=0),
                       qd_max=np.min([lim.qd_max for lim in limits], axis=0),
                       qdd_max=np.min([lim.qdd_max for lim in limits], axis=0))


def _mdh(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -d * sa],
            [st * sa, ct * sa, ca, d * ca],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_forward_kinematics(q: np.ndarray, tool_offset: float = FLANGE_D) -> np.ndarray:
    """Forward kinematics from the published DH table.

    Args:
        q: (7,) joint positions, rad.
        tool_offset: distance along z7 of the point of interest, m (flange by default).

    Returns:
        (4, 4) homogeneous transform of the tool frame in the base frame (before the hand's -45 deg yaw).
    """
    t = np.eye(4)
    for i in range(N_JOINTS):
        t = t @ _mdh(DH_A[i], DH_D[i], DH_ALPHA[i], float(q[i]))
    tool = np.eye(4)
    tool[2, 3] = tool_offset
    return t @ tool


def _compose(t: np.ndarray, link: np.ndarray) -> np.ndarray:
    """t @ link for stacks of 4 x 4 transforms, as a product summed along a row's own last axis: each row's bits do
    not depend on how many rows are stacked (a matrix product's kernel may change with the batch), so a batch of
    arm states gives each state exactly what it alone gives (the simulated human's look-ahead against the env's own
    step)."""
    return (t[:, :, None, :] * link.transpose(0, 2, 1)[:, None, :, :]).sum(axis=-1)


def fingertip_kinematics(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fingertip centres (site "ee") and their position Jacobians for many arm poses at once, from the DH table.

    Each row is computed by elementwise operations and sums along its own axes, so it is bit for bit the same in
    any batch.

    Args:
        q: (n, 7) joint positions, rad.

    Returns:
        (n, 3) positions, m, and (n, 3, 7) Jacobians, m/rad, in the base frame (:func:`dh_forward_kinematics` row
        by row, in one pass; joint i turns about the z axis of its modified-DH frame).
    """
    q = np.asarray(q, dtype=np.float64)
    n = len(q)
    t = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    axes, origins = np.empty((n, N_JOINTS, 3)), np.empty((n, N_JOINTS, 3))
    for i in range(N_JOINTS):
        ca, sa = np.cos(DH_ALPHA[i]), np.sin(DH_ALPHA[i])
        ct, st = np.cos(q[:, i]), np.sin(q[:, i])
        link = np.zeros((n, 4, 4))
        link[:, 0, 0], link[:, 0, 1], link[:, 0, 3] = ct, -st, DH_A[i]
        link[:, 1, 0], link[:, 1, 1], link[:, 1, 2], link[:, 1, 3] = st * ca, ct * ca, -sa, -DH_D[i] * sa
        link[:, 2, 0], link[:, 2, 1], link[:, 2, 2], link[:, 2, 3] = st * sa, ct * sa, ca, DH_D[i] * ca
        link[:, 3, 3] = 1.0
        t = _compose(t, link)
        axes[:, i], origins[:, i] = t[:, :3, 2], t[:, :3, 3]
    tip = t[:, :3, 3] + t[:, :3, 2] * (FLANGE_D + FINGERTIP_OFFSET)
    r = tip[:, None, :] - origins  # joint i's axis crossed with its lever arm to the tip, component by component
    jac = np.stack([axes[..., 1] * r[..., 2] - axes[..., 2] * r[..., 1],
                    axes[..., 2] * r[..., 0] - axes[..., 0] * r[..., 2],
                    axes[..., 0] * r[..., 1] - axes[..., 1] * r[..., 0]], axis=1)
    return tip, jac


def fingertip_positions(q: np.ndarray) -> np.ndarray:
    """Fingertip centres (n, 3), m, of (n, 7) joint positions (:func:`fingertip_kinematics`)."""
    return fingertip_kinematics(q)[0]


def damped_least_squares(jac: np.ndarray, rhs: np.ndarray, damping_sq: float, w_inv: np.ndarray | None = None
                         ) -> np.ndarray:
    """The least (weighted) joint change that realises a task-space change: W^-1 J^T (J W^-1 J^T + d I)^-1 rhs.

    Args:
        jac: (m, n) Jacobian rows of the task.
        rhs: (m,) task-space change (or (m, k) of them).
        damping_sq: d, the squared damping (it keeps the solve finite near singularities).
        w_inv: (n, n) inverse joint weights (None: unweighted).

    Returns:
        (n,) joint change (or (n, k)).
    """
    if w_inv is None:
        return jac.T @ np.linalg.solve(jac @ jac.T + damping_sq * np.eye(len(jac)), rhs)
    jw = jac @ w_inv
    return w_inv @ jac.T @ np.linalg.solve(jw @ jac.T + damping_sq * np.eye(len(jac)), rhs)


def velocity_limit(max_joint_speed: float) -> np.ndarray:
    """Per-joint velocity bound of an action space capped at ``max_joint_speed`` rad/s (never above the Panda's)."""
    return np.minimum(np.full(N_JOINTS, max_joint_speed), QD_MAX)


def guard_velocity(qd: np.ndarray, q: np.ndarray, dt: float, qd_max: np.ndarray = QD_MAX,
                   limits: JointLimits = PANDA) -> np.ndarray:
    """Make a joint-velocity command safe to send to the arm.

    A command with any non-finite entry becomes a stop (all zeros): a corrupt command must never move the arm.
    Each joint is clipped to its velocity limit and, so that integrating it over ``dt`` cannot leave the joint
    range, to the room left before the position limit.

    Args:
        qd: (7,) commanded joint velocities, rad/s (any other number of entries is a stop).
        q: (7,) current joint positions, rad.
        dt: control period the command is held for, s.
        qd_max: (7,) velocity limits to clip to, rad/s (never above those of ``limits``).
        limits: the arm's joint limits (the Panda's by default).

    Returns:
        (7,) safe joint velocities, rad/s.
    """
    return guard_velocities(np.asarray(qd, dtype=np.float64).reshape(1, -1), np.asarray(q)[None], dt, qd_max,
                            limits)[0]


def guard_velocities(qd: np.ndarray, q: np.ndarray, dt: float, qd_max: np.ndarray = QD_MAX,
                     limits: JointLimits = PANDA) -> np.ndarray:
    """:func:`guard_velocity` for n commands at once, row by row: (n, 7) commands and (n, 7) joint positions give
    (n, 7) safe velocities (the simulated human's look-ahead guards a command per candidate). A row with a
    non-finite entry, in its command or its joint positions, is a stop; commands not of 7 entries are all stops."""
    q = np.asarray(q, dtype=np.float64)
    qd = np.asarray(qd, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != N_JOINTS or qd.shape != q.shape:
        return np.zeros((len(q), N_JOINTS))
    finite = np.isfinite(qd).all(axis=1) & np.isfinite(q).all(axis=1)
    bad = not finite.all()
    if bad:  # computed on zeros (no invalid-value warnings), stopped below
        qd, q = np.where(finite[:, None], qd, 0.0), np.where(finite[:, None], q, 0.0)
    limit = np.minimum(np.asarray(qd_max, dtype=np.float64), limits.qd_max)
    out = np.clip(qd, -limit, limit)
    room_up = np.maximum(limits.q_max - q, 0.0) / dt
    room_down = np.maximum(q - limits.q_min, 0.0) / dt
    out = np.clip(out, -room_down, room_up)
    if bad:
        out[~finite] = 0.0
    return out


@dataclass(frozen=True)
class Servo:
    """The arm's joint servos: force = kp (setpoint - q) - kv qdot, clipped to +-force_max (MuJoCo intvelocity).

    The set-point integrates the commanded velocity qd; in free motion it leads the joint by qd kv/kp. Two rules,
    applied at every control step, keep it honest:

    * Anti-wind-up: the set-point stays within ``[q + min(0, qd kv/kp), q + max(0, qd kv/kp)] +- force_max/kp``:
      the free-motion lead in the commanded direction plus the offset at which the servo reaches its torque
      limit. Free motion and holding a load are untouched; a joint blocked by a contact cannot run its
      set-point ahead (unbounded, it kept pushing for seconds after the stick was released).
    * Brake on release: a joint whose command turns zero has its set-point moved to where the joint is, so
      letting go of the stick stops the arm at once. While the command stays zero the set-point stays put and
      the servo holds the pose against loads.
    """

    kp: np.ndarray
    """(7,) stiffness, N m / rad."""
    kv: np.ndarray
    """(7,) damping, N m s / rad."""
    force_max: np.ndarray
    """(7,) torque limits, N m."""

    @classmethod
    def of(cls, model: Any, actuators: np.ndarray) -> Servo:
        """The servos of ``model``'s intvelocity ``actuators`` (biasprm = (0, -kp, -kv))."""
        bias = model.actuator_biasprm[actuators]
        return cls(kp=-bias[:, 1].copy(), kv=-bias[:, 2].copy(),
                   force_max=model.actuator_forcerange[actuators, 1].copy())

    def setpoint(self, setpoint: np.ndarray, q: np.ndarray, command: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """The set-point to step from, given the new and the previous command (all (..., 7); rad, rad/s).

        Returns:
            (..., 7) set-points, rad.
        """
        setpoint = np.where((command == 0.0) & (previous != 0.0), q, setpoint)
        lead = command * self.kv / self.kp
        band = self.force_max / self.kp
        return np.clip(setpoint, q + np.minimum(lead, 0.0) - band, q + np.maximum(lead, 0.0) + band)
