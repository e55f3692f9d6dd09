"""Pouring: tilt a held cup so that it pours into a bowl (scene: docs/environments.md)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ula.envs.base import PandaTaskEnv
from ula.envs.registry import TASKS
from ula.envs.robot import ASSETS

CUP_HEIGHT = 0.10  # m, base to mouth
BOWL_RIM = 0.05  # m, height of the bowl's rim above the table
# p(M): bowl centre on the table (m, robot base frame).
PLACEMENT_RANGE = {"x": (0.45, 0.62), "y": (-0.20, 0.20)}


class PouringEnv(PandaTaskEnv):
    """Panda holding a cup, and a bowl. s_O = (cup relative to the bowl, cup pose, bowl position).

    The observation is (q1..q7, lip_height, mouth_dx, mouth_dy, mouth_dz, cup_x, cup_y, cup_z, tilt, bowl_x,
    bowl_y): ``lip_height`` is the height of the cup's mouth above its base (``CUP_HEIGHT * cos(tilt)``: 0.10 m
    upright, 0 lying, negative when pouring); ``mouth_d*`` is the mouth minus the centre of the bowl's rim;
    ``cup_*`` the cup base and ``tilt`` the angle of the cup's axis from the vertical (rad); ``bowl_*`` the bowl
    centre. The entropy term and the state error use (lip_height, mouth_dx, mouth_dy, mouth_dz): all in metres,
    and the same for every bowl placement, so one goal serves every placement.

    The cup is held by a weld equality (``grasp`` in ``assets/pouring.xml``): it follows the hand as a physical
    body but never drops. Its pose at reset is the held pose of the episode's arm configuration.

    Reset options: ``placement`` (dict x, y), ``q`` (7 joint positions), ``gripper_open`` (bool).
    """

    scene_xml = ASSETS / "pouring.xml"
    object_names = ("lip_height", "mouth_dx", "mouth_dy", "mouth_dz", "cup_x", "cup_y", "cup_z", "tilt", "bowl_x",
                    "bowl_y")
    entropy_names = ("lip_height", "mouth_dx", "mouth_dy", "mouth_dz")
    error_names = ("lip_height", "mouth_dx", "mouth_dy", "mouth_dz")
    contact_sites = ("bowl",)
    task = TASKS["pouring"]
    placement_range = PLACEMENT_RANGE
    placement_body = "bowl"

    def __init__(self, gripper: str = "open", **kwargs: Any) -> None:
        super().__init__(gripper=gripper, **kwargs)
        self._cup = self.model.body("cup").id
        self._cup_qpos = self.model.joint("cup").qposadr[0]
        self._cup_qvel = self.model.joint("cup").dofadr[0]
        self._hand = self.model.body("hand").id
        self._mouth = self.model.site("cup_mouth").id
        self._bowl = self.model.site("bowl").id
        grasp = self.model.equality("grasp")
        self._grasp_pos = grasp.data[3:6].copy()
        self._grasp_quat = grasp.data[6:10].copy()

    def reset_objects(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        # The cup starts in the hand: its pose is the hand's (for this episode's q) composed with the grasp.
        mujoco.mj_kinematics(self.model, self.data)
        pos, quat = np.zeros(3), np.zeros(4)
        mujoco.mju_mulPose(pos, quat, self.data.xpos[self._hand], self.data.xquat[self._hand], self._grasp_pos,
                           self._grasp_quat)
        self.data.qpos[self._cup_qpos:self._cup_qpos + 3] = pos
        self.data.qpos[self._cup_qpos + 3:self._cup_qpos + 7] = quat
        self.data.qvel[self._cup_qvel:self._cup_qvel + 6] = 0.0

    def object_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        data = self.data if data is None else data
        base = data.xpos[self._cup]
        axis_z = float(np.clip(data.xmat[self._cup][8], -1.0, 1.0))  # z of the cup's axis in the world
        mouth = data.site_xpos[self._mouth] - data.site_xpos[self._bowl]
        bowl = data.site_xpos[self._bowl]
        return np.array([CUP_HEIGHT * axis_z, *mouth, *base, np.arccos(axis_z), bowl[0], bowl[1]])
