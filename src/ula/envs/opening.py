"""Opening: pull a drawer open or push it closed (scene: docs/environments.md)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ula.envs.base import PandaTaskEnv
from ula.envs.registry import TASKS
from ula.envs.robot import ASSETS

DRAWER_TRAVEL = 0.25  # m, slide-joint range
# p(M): cabinet front-face centre (m, robot base frame) and yaw (rad) about the vertical.
PLACEMENT_RANGE = {"x": (0.60, 0.72), "y": (-0.15, 0.15), "yaw": (-0.26, 0.26)}


class OpeningEnv(PandaTaskEnv):
    """Panda and a drawer cabinet. s_O = (drawer opening, handle position).

    The observation is (q1..q7, opening, handle_x, handle_y, handle_z): the handle position tells a state-
    conditioned policy or decoder where this episode's cabinet stands; the entropy term and the state error use
    the opening alone (the robot cannot move the cabinet).

    Reset options: ``placement`` (dict x, y, yaw), ``opening`` (m), ``q`` (7 joint positions). Without an
    ``opening`` option, the initial opening is drawn uniformly over the drawer's travel with probability
    ``random_opening_prob`` and is 0 (closed) otherwise: open starts are what make closing worth learning.
    """

    scene_xml = ASSETS / "opening.xml"
    object_names = ("opening", "handle_x", "handle_y", "handle_z")
    entropy_names = ("opening",)
    error_names = ("opening",)
    contact_sites = ("handle",)
    task = TASKS["opening"]
    number_options = ("opening",)
    placement_range = PLACEMENT_RANGE
    placement_body = "cabinet"

    def __init__(self, random_opening_prob: float = 0.7, **kwargs: Any) -> None:
        self.random_opening_prob = random_opening_prob
        super().__init__(**kwargs)
        self._drawer_qpos = self.model.joint("drawer").qposadr[0]
        self._handle = self.model.site("handle").id

    def reset_objects(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        if "opening" in options:
            opening = float(options["opening"])
        elif rng.uniform() < self.random_opening_prob:
            opening = float(rng.uniform(0.0, DRAWER_TRAVEL))
        else:
            opening = 0.0
        self.data.qpos[self._drawer_qpos] = np.clip(opening, 0.0, DRAWER_TRAVEL)

    def object_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        data = self.data if data is None else data
        return np.concatenate([[data.qpos[self._drawer_qpos]], data.site_xpos[self._handle]])

