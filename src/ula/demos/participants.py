"""Simulated participants: how each one turns an end-effector target into joint velocities.

*Teleop* participants drive the hand with a joystick (end-effector velocity control through the damped
Jacobian pseudo-inverse); they differ in hand speed, how they switch between the joystick's modes (linear-xy,
linear-z, angular: one at a time in a preferred order, or blended) and how early they ease off the stick.
*Kinesthetic* participants guide the arm by hand; they differ in which joints they move (a cost per joint),
the posture they hold the arm in (elbow / swivel, pulled toward in the nullspace), how closely they keep the
hand's orientation, and speed. Free motions go straight in joint space to the inverse-kinematics solution of
the segment's end; contact motions follow IK solutions of points a few centimetres ahead.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ula.demos.tasks import Phase
from ula.envs import robot
from ula.envs.arm import ArmKinematics, Pose, rotation_error

MODES = ("xy", "z", "rot")


@dataclass(frozen=True)
class TeleopParticipant:
    """One joystick user.

    Attributes:
        pid: participant id.
        speed: hand speed at full stick, m/s.
        angular_speed: hand rotation rate at full stick, rad/s.
        modes: order in which the joystick's modes are used.
        one_mode_at_a_time: moves one mode (axis group) at a time; else all at once.
        ease: distance from the target within which the stick is eased off proportionally, m.
    """

    pid: int
    speed: float
    angular_speed: float
    modes: tuple[str, ...]
    one_mode_at_a_time: bool
    ease: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def command(self, kin: ArmKinematics, target: Pose, phase: Phase, memory: dict[str, Any]) -> np.ndarray:
        """Joint velocities (7,) rad/s toward ``target``."""
        pos, rot = kin.pose()
        lin, ang = target[0] - pos, rotation_error(target[1], rot)
        if self.one_mode_at_a_time:
            errors = {"xy": np.linalg.norm(lin[:2]) > 0.5 * phase.tol, "z": abs(lin[2]) > 0.5 * phase.tol,
                      "rot": np.linalg.norm(ang) > 0.03}
            mode = next((m for m in self.modes if errors[m]), None)
            lin = lin * np.array([mode == "xy", mode == "xy", mode == "z"], dtype=np.float64)
            ang = ang * float(mode == "rot")
        twist = np.zeros(6)
        if (n := np.linalg.norm(lin)) > 1e-9:
            twist[:3] = lin / n * self.speed * min(1.0, n / self.ease)
        if (n := np.linalg.norm(ang)) > 1e-9:
            twist[3:] = ang / n * self.angular_speed * min(1.0, n / 0.2)
        return kin.resolved_rate(twist)


@dataclass(frozen=True)
class KinestheticParticipant:
    """One person guiding the arm by hand.

    Attributes:
        pid: participant id.
        style: a few words on the strategy.
        weights: (7,) cost of moving each joint (high: held back; the inverse kinematics moves the others).
        posture: (7,) offset from ``robot.HOME_Q`` of the preferred posture, rad (held in the nullspace).
        rot_weight: how closely the hand's orientation is kept (m per rad in the IK error).
        joint_speed: speed of the fastest-moving joint, rad/s.
        free_yaw: does not care how the hand is turned about its own axis (more freedom for the joints).
    """

    pid: int
    style: str
    weights: tuple[float, ...]
    posture: tuple[float, ...]
    rot_weight: float
    joint_speed: float
    free_yaw: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def command(self, kin: ArmKinematics, target: Pose, phase: Phase, memory: dict[str, Any]) -> np.ndarray:
        q = kin.env.joint_positions()
        posture = robot.HOME_Q + np.array(self.posture)
        if phase.contact:  # short steps along the object's motion, re-solved every period
            pos = kin.pose()[0]
            delta = target[0] - pos
            delta *= min(1.0, 0.025 / max(np.linalg.norm(delta), 1e-9))
            goal = kin.ik((pos + delta, target[1]), q, np.array(self.weights), posture, rot_weight=self.rot_weight,
                          iters=15, free_yaw=self.free_yaw)
        else:  # one IK solution per segment, reached in a straight joint-space line
            if "q_goal" not in memory:
                memory["q_goal"] = kin.ik(target, q, np.array(self.weights), posture, rot_weight=self.rot_weight,
                                         free_yaw=self.free_yaw)
            goal = memory["q_goal"]
        qd = (goal - q) / kin.env.control_dt
        peak = np.max(np.abs(qd))
        return qd * min(1.0, self.joint_speed / peak) if peak > 0 else qd


def teleop_participants(n: int = 7, seed: int = 0) -> list[TeleopParticipant]:
    """``n`` joystick users with seeded, small differences in speed, mode order and mode switching."""
    rng = np.random.default_rng([seed, 1])
    orders = [("xy", "z", "rot"), ("z", "xy", "rot"), ("rot", "xy", "z"), ("xy", "rot", "z")]
    return [TeleopParticipant(pid=i, speed=float(rng.uniform(0.07, 0.12)), angular_speed=float(rng.uniform(0.4, 0.7)),
                              modes=orders[i % len(orders)], one_mode_at_a_time=bool(i % 3 != 2),
                              ease=float(rng.uniform(0.02, 0.04)))
            for i in range(n)]


# Strategies of the kinesthetic participants: (style, joint costs, posture offset from HOME_Q, hand's turn free).
_STRATEGIES = (
    ("all joints evenly", (1, 1, 1, 1, 1, 1, 1), (0, 0, 0, 0, 0, 0, 0), False),
    ("shoulder and elbow, wrist kept still", (1, 1, 1, 1, 8, 8, 8), (0, 0, 0, 0, 0, 0, 0), True),
    ("wrist first, shoulder held back", (6, 4, 6, 2, 1, 1, 1), (0, 0, 0, 0, 0, 0, 0), False),
    ("elbow swung left", (1, 1, 1, 1, 1, 1, 1), (-0.4, 0, 0.6, 0, 0, 0, 0), False),
    ("elbow swung right", (1, 1, 1, 1, 1, 1, 1), (0.4, 0, -0.6, 0, 0, 0, 0), False),
    ("upper arm turned (joint 3), elbow high", (2, 1, 0.5, 1, 2, 1, 2), (0, -0.3, 0.3, 0.3, 0, 0, 0), False),
    ("base turned (joint 1) rather than the wrist", (0.5, 1, 3, 1, 3, 1, 4), (0, 0.2, 0, -0.2, 0, 0, 0), True),
)


def kinesthetic_participants(n: int = 7, seed: int = 0) -> list[KinestheticParticipant]:
    """``n`` people guiding the arm, cycling through seven strategies, with seeded speed and weight jitter."""
    rng = np.random.default_rng([seed, 2])
    out = []
    for i in range(n):
        style, weights, posture, free_yaw = _STRATEGIES[i % len(_STRATEGIES)]
        jitter = rng.uniform(0.8, 1.25, robot.N_JOINTS)
        out.append(KinestheticParticipant(
            pid=i, style=style, weights=tuple(float(w) for w in np.array(weights) * jitter),
            posture=tuple(float(p) for p in posture), rot_weight=float(rng.uniform(0.3, 1.0)),
            joint_speed=float(rng.uniform(0.3, 0.8)), free_yaw=free_yaw))
    return out
