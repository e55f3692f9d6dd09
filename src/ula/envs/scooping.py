"""Scooping: scoop a hinged lid open or push it closed (scene: docs/environments.md)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ula.envs.base import PandaTaskEnv
from ula.envs.registry import TASKS
from ula.envs.robot import ASSETS

LID_RANGE = 1.9  # rad, hinge range (0 = closed)
# p(M): box front-face centre (m, robot base frame) and yaw (rad) about the vertical.
PLACEMENT_RANGE = {"x": (0.50, 0.58), "y": (-0.15, 0.15), "yaw": (-0.26, 0.26)}


class ScoopingEnv(PandaTaskEnv):
    """Panda and a box with a hinged lid. s_O = (lid angle, position of the lid's front edge).

    The observation is (q1..q7, lid_angle, edge_x, edge_y, edge_z): the angle in rad (0 closed), the edge the
    centre of the lid's front lip in m. The edge position tells a state-conditioned policy where this episode's
    box stands and how high the lip is; the entropy term and the state error use the angle alone.

    Reset options: ``placement`` (dict x, y, yaw), ``lid_angle`` (rad), ``q`` (7 joint positions),
    ``gripper_open`` (bool). Without a ``lid_angle`` option, the initial angle is drawn uniformly over the
    hinge's range with probability ``random_angle_prob`` and is 0 (closed) otherwise: a closed lid must be
    scooped up from under its lip, a raised one can also be pushed further open from the front or pushed shut
    from above.
    """

    scene_xml = ASSETS / "scooping.xml"
    object_names = ("lid_angle", "edge_x", "edge_y", "edge_z")
    entropy_names = ("lid_angle",)
    error_names = ("lid_angle",)
    contact_sites = ("lid_edge",)
    task = TASKS["scooping"]
    number_options = ("lid_angle",)
    placement_range = PLACEMENT_RANGE
    placement_body = "box"

    def __init__(self, random_angle_prob: float = 0.7, **kwargs: Any) -> None:
        self.random_angle_prob = random_angle_prob
        super().__init__(**kwargs)
        self._lid_qpos = self.model.joint("lid").qposadr[0]
        self._edge = self.model.site("lid_edge").id

    def reset_objects(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        if "lid_angle" in options:
            angle = float(options["lid_angle"])
        elif rng.uniform() < self.random_angle_prob:
            angle = float(rng.uniform(0.0, LID_RANGE))
        else:
            angle = 0.0
        self.data.qpos[self._lid_qpos] = np.clip(angle, 0.0, LID_RANGE)

    def object_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        data = self.data if data is None else data
        return np.concatenate([[data.qpos[self._lid_qpos]], data.site_xpos[self._edge]])
