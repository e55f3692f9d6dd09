"""The arm's kinematics, in one place for everything that moves the hand: end-effector pose, Jacobian,
resolved-rate control (twist -> joint velocities within the limits) and weighted IK.

Used by the demonstrators (:mod:`ula.demos`), the teleoperation backend, its safety layer and its end-effector
baseline (:mod:`ula.teleop`) and the scripted drawer decoder. Every query reads the arm through the env's own model;
forward and inverse kinematics run on a scratch ``MjData`` so the simulated state is never disturbed.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ula.envs import robot
from ula.envs.base import PandaTaskEnv
from ula.envs.robot import damped_least_squares

Pose = tuple[np.ndarray, np.ndarray]
"""(position (3,) m, rotation (3, 3)) of the end-effector site "ee" in the world frame."""


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) rad that rotates ``current`` onto ``target`` (both (3, 3), world frame)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (target @ current.T).reshape(-1))
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def rot_z(angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` rad about the world's vertical."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` rad about the unit vector ``axis``."""
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), float(angle))
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def twist_to_joint_velocity(jac: np.ndarray, twist: np.ndarray, q: np.ndarray, dt: float, damping: float,
                            margin: float) -> np.ndarray:
    """Joint velocities that realise an end-effector twist with the damped pseudo-inverse, limits respected.

    Joints that would enter their limit margin within ``dt`` are locked and the others solve again, so the hand
    keeps its direction while a joint rests at its limit.

    Args:
        jac: (6, 7) end-effector Jacobian, linear rows first.
        twist: (6,) desired hand twist [vx, vy, vz (m/s), wx, wy, wz (rad/s)].
        q: (7,) joint positions, rad.
        dt: look-ahead for the limit check (one control period), s.
        damping: damping of the pseudo-inverse (lambda in J^T (J J^T + lambda^2 I)^-1).
        margin: distance from a joint limit at which a joint is locked, rad.

    Returns:
        (7,) joint velocities, rad/s (all zero if every joint would be locked).
    """
    active = np.ones(robot.N_JOINTS, dtype=bool)
    qd = np.zeros(robot.N_JOINTS)
    for _ in range(robot.N_JOINTS):
        ja = jac[:, active]
        qd = np.zeros(robot.N_JOINTS)
        qd[active] = damped_least_squares(ja, twist, damping**2)
        nxt = q + qd * dt
        hits = active & (((nxt > robot.Q_MAX - margin) & (qd > 0)) | ((nxt < robot.Q_MIN + margin) & (qd < 0)))
        if not hits.any():
            break
        active &= ~hits
        if not active.any():
            return np.zeros(robot.N_JOINTS)
    return qd


class ArmKinematics:
    """Named kinematic queries of one env's arm.

    Args:
        env: the (unwrapped) task env; its model is shared, its data is only read.
    """

    def __init__(self, env: PandaTaskEnv) -> None:
        self.env = env
        self.model = env.model
        self.scratch = mujoco.MjData(env.model)
        self.ee = env.model.site("ee").id
        self.qadr = np.array([env.model.joint(n).qposadr[0] for n in robot.JOINT_NAMES])
        self.dofs = np.array([env.model.joint(n).dofadr[0] for n in robot.JOINT_NAMES])
        self._jp = np.zeros((3, env.model.nv))
        self._jr = np.zeros((3, env.model.nv))
        self.home_rot = self.fk(robot.HOME_Q)[1]

    def pose(self, data: mujoco.MjData | None = None) -> Pose:
        """The end-effector pose of ``data`` (default: the env's)."""
        data = self.env.data if data is None else data
        return data.site_xpos[self.ee].copy(), data.site_xmat[self.ee].reshape(3, 3).copy()

    def jacobian(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """(6, 7) Jacobian of site "ee" over the arm joints (linear rows first) at ``data`` (positions current)."""
        data = self.env.data if data is None else data
        mujoco.mj_jacSite(self.model, data, self._jp, self._jr, self.ee)
        return np.vstack([self._jp[:, self.dofs], self._jr[:, self.dofs]])

    def fk(self, q: np.ndarray) -> Pose:
        """End-effector pose at joint positions ``q`` (7,) rad, on the scratch data."""
        self.scratch.qpos[:] = self.env.data.qpos
        self.scratch.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.scratch)
        mujoco.mj_comPos(self.model, self.scratch)
        return self.pose(self.scratch)

    def resolved_rate(self, twist: np.ndarray, damping: float = 0.05, margin: float = 0.05) -> np.ndarray:
        """Joint velocities (7,) rad/s realising ``twist`` (6,) [m/s, rad/s] by the damped pseudo-inverse.

        Joints that would enter their limit margin within one control period are locked and the rest solve
        again (a joystick user's hand keeps its direction while a joint rests at its limit).
        """
        return twist_to_joint_velocity(self.jacobian(), twist, self.env.joint_positions(),
                                             self.env.control_dt, damping, margin)

    def ik(self, target: Pose, q0: np.ndarray, weights: np.ndarray, posture: np.ndarray,
           posture_gain: float = 0.1, rot_weight: float = 1.0, iters: int = 40, free_yaw: bool = False
           ) -> np.ndarray:
        """Joint positions (7,) rad putting the end-effector at ``target``, by weighted damped least squares.

        Args:
            target: desired pose.
            q0: (7,) start of the iteration, rad (the arm's current joints: the solution stays near them).
            weights: (7,) cost of moving each joint (high: the joint is held back, so others do the work).
            posture: (7,) preferred joints, rad; pulled toward in the Jacobian's nullspace (elbow / swivel).
            posture_gain: fraction of the posture error corrected per iteration.
            rot_weight: weight of the orientation error against the position error (m per rad).
            iters: iterations.
            free_yaw: leave the hand's rotation about its own axis free (a 5-D task: more redundancy).
        """
        w_inv = np.diag(1.0 / np.asarray(weights, dtype=np.float64))
        scale = np.array([1.0, 1.0, 1.0, rot_weight, rot_weight, rot_weight])
        q = np.array(q0, dtype=np.float64)
        for _ in range(iters):
            pos, rot = self.fk(q)
            err_r, jac = rotation_error(target[1], rot), self.jacobian(self.scratch)
            if free_yaw:
                drop = np.eye(3) - np.outer(rot[:, 2], rot[:, 2])
                err_r, jac = drop @ err_r, np.vstack([jac[:3], drop @ jac[3:]])
            err = scale * np.concatenate([target[0] - pos, err_r])
            jac = scale[:, None] * jac
            step = damped_least_squares(jac, err, 1e-4, w_inv)
            pinv = damped_least_squares(jac, np.eye(6), 1e-4, w_inv)
            null = (np.eye(robot.N_JOINTS) - pinv @ jac) @ (posture_gain * (posture - q))
            q = np.clip(q + np.clip(step + null, -0.3, 0.3), robot.Q_MIN + 0.02, robot.Q_MAX - 0.02)
            if np.linalg.norm(err) < 1e-4:
                break
        return q
