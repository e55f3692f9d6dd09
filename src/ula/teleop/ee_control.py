"""The End-Effector baseline of the paper: the 2-D stick drives the hand's velocity, one mode at a time.

Modes (the toggle button steps through them, as on commercial assistive-arm joysticks):

============  ==========================================  ================================================
mode          stick up / down (u[1])                      stick right / left (u[0])
============  ==========================================  ================================================
linear-xy     +x / -x: away from / toward the robot base  -y / +y: to the right / left, seen from the base
linear-z      +z / -z: up / down                          yaw about the vertical, clockwise seen from above
angular       pitch about the base y axis                 roll about the base x axis
============  ==========================================  ================================================

Each twist (linear m/s, angular rad/s, base frame, about the end-effector point) becomes joint velocities with
a damped pseudo-inverse of the Jacobian of site "ee" (:func:`ula.envs.arm.twist_to_joint_velocity`). Joints that
would move into their limit margin within one period are locked and the rest solve again, so the hand keeps its
direction while a joint rests at its limit. The safety layer still checks the result.
"""

from __future__ import annotations

import numpy as np

from ula.envs import robot
from ula.envs.arm import twist_to_joint_velocity
from ula.errors import ConfigError
from ula.settings import NonNegativeFloat, PositiveFloat, settings
from ula.teleop.backend import RobotState
from ula.teleop.mappings import Mapping

EE_MODES = ("linear-xy", "linear-z", "angular")


@settings
class EEConfig:
    """End-effector velocity control settings."""

    linear_speed: PositiveFloat = 0.1
    """Hand speed at full stick, m/s."""
    angular_speed: PositiveFloat = 0.5
    """Hand rotation rate at full stick, rad/s."""
    damping: NonNegativeFloat = 0.05
    """Damping lambda of the pseudo-inverse J^T (J J^T + lambda^2 I)^-1 (m; trades accuracy near
    singularities for bounded joint speeds)."""
    limit_margin: NonNegativeFloat = 0.05
    """Joints this close to a limit (rad) and moving toward it are locked."""
    dt: PositiveFloat = 0.1
    """Look-ahead for the joint-limit check, s (one control period)."""


def stick_to_twist(u: np.ndarray, mode: str, config: EEConfig) -> np.ndarray:
    """The hand twist (6,) [vx, vy, vz (m/s), wx, wy, wz (rad/s)] for stick u (2,) in ``mode``."""
    x, y = float(u[0]), float(u[1])
    v, w = config.linear_speed, config.angular_speed
    if mode == "linear-xy":
        return np.array([y * v, -x * v, 0.0, 0.0, 0.0, 0.0])
    if mode == "linear-z":
        return np.array([0.0, 0.0, y * v, 0.0, 0.0, -x * w])
    if mode == "angular":
        return np.array([0.0, 0.0, 0.0, x * w, y * w, 0.0])
    raise ConfigError(f"unknown end-effector mode '{mode}'; modes: {', '.join(EE_MODES)}")


class EndEffectorMapping(Mapping):
    """End-effector velocity control (the paper's baseline); modes :data:`EE_MODES`."""

    kind = "end-effector"
    modes = EE_MODES

    def __init__(self, config: EEConfig | None = None) -> None:
        super().__init__()
        self.config = config or EEConfig()

    def command(self, u: np.ndarray, state: RobotState) -> np.ndarray:
        if not np.any(u):
            return np.zeros(robot.N_JOINTS)
        cfg = self.config
        return twist_to_joint_velocity(state.jac, stick_to_twist(u, self.mode_name, cfg), state.q, cfg.dt,
                                       cfg.damping, cfg.limit_margin)
