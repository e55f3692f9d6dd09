"""Reaching: bring the end-effector to one of three cups (scene: docs/environments.md)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ula.envs.base import PandaTaskEnv
from ula.envs.registry import TASKS
from ula.envs.robot import ASSETS

# p(M): the row's origin (middle cup's base centre, m, robot base frame) and yaw (rad) about the vertical.
PLACEMENT_RANGE = {"x": (0.45, 0.60), "y": (-0.08, 0.08), "yaw": (-0.35, 0.35)}
CUPS = ("cup1", "cup2", "cup3")


class ReachingEnv(PandaTaskEnv):
    """Panda and three static cups in a row. s_O = (end-effector in the row's frame, cup positions).

    The observation is (q1..q7, ee_along, ee_across, ee_above, cup1_x, cup1_y, cup2_x, cup2_y, cup3_x, cup3_y):
    ``ee_*`` is the end-effector relative to the middle cup's target, in the row's frame (along the row toward
    cup 3, across it, and up), in m; ``cupK_*`` are the cups' positions on the table. The cups never move, so
    the "object state" that changes is where the hand is relative to them: the entropy term and the state error
    use ``ee_*``. The goal "end-effector at cup K" is that cup's target in the row's frame, the same for every
    placement, and the state error ||ee_* - goal|| is exactly the end-effector's distance to that target.

    Reset options: ``placement`` (dict x, y, yaw), ``q`` (7 joint positions), ``gripper_open`` (bool).
    """

    scene_xml = ASSETS / "reaching.xml"
    object_names = ("ee_along", "ee_across", "ee_above", "cup1_x", "cup1_y", "cup2_x", "cup2_y", "cup3_x", "cup3_y")
    entropy_names = ("ee_along", "ee_across", "ee_above")
    error_names = ("ee_along", "ee_across", "ee_above")
    contact_sites = CUPS
    task = TASKS["reaching"]
    placement_range = PLACEMENT_RANGE
    placement_body = "cups"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._row = self.model.body("cups").id
        self._targets = [self.model.site(c).id for c in CUPS]
        self._cups = [self.model.body(c).id for c in CUPS]

    def reset_objects(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        """Nothing to set: the cups are static and placed by :meth:`apply_placement`."""

    def object_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        data = self.data if data is None else data
        rot = data.xmat[self._row].reshape(3, 3)  # columns: the row's axes in the world
        rel = rot.T @ (data.site_xpos[self._ee] - data.site_xpos[self._targets[1]])
        # Row frame axes: x across the row (away from the robot at yaw 0), y along it (toward cup 3), z up.
        cups = np.concatenate([data.xpos[c][:2] for c in self._cups])
        return np.concatenate([[rel[1], rel[0], rel[2]], cups])
