"""Pushing: push a ball to places on the table (scene: docs/environments.md)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ula.envs.base import PandaTaskEnv
from ula.envs.registry import TASKS
from ula.envs.robot import ASSETS

BALL_RADIUS = 0.03  # m
# p(M): the ball's start spot on the table (m, robot base frame), drawn per episode.
PLACEMENT_RANGE = {"x": (0.42, 0.56), "y": (-0.10, 0.10)}


class PushingEnv(PandaTaskEnv):
    """Panda and a ball on the table. s_O = (ball x, ball y).

    The observation is (q1..q7, ball_x, ball_y) in m; the entropy term and the state error use both. The
    placement is where the ball starts: a fresh spot every episode (so pushes in every direction pay), and for
    evaluation the spots of unseen placements.

    Reset options: ``placement`` (dict x, y), ``ball_x`` / ``ball_y`` (m, override the placement's spot),
    ``q`` (7 joint positions), ``gripper_open`` (bool).
    """

    scene_xml = ASSETS / "pushing.xml"
    object_names = ("ball_x", "ball_y")
    entropy_names = ("ball_x", "ball_y")
    error_names = ("ball_x", "ball_y")
    contact_sites = ("ball",)
    loose_bodies = ("ball",)
    task = TASKS["pushing"]
    number_options = ("ball_x", "ball_y")
    placement_range = PLACEMENT_RANGE

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._ball_qpos = self.model.joint("ball").qposadr[0]
        self._ball_qvel = self.model.joint("ball").dofadr[0]
        self._ball = self.model.body("ball").id

    def apply_placement(self, placement: dict[str, float]) -> None:
        # No static bodies: the placement is the ball's rest pose, also its default (qpos0) in the model.
        adr = self.model.joint("ball").qposadr[0]
        self.model.qpos0[adr:adr + 7] = (placement["x"], placement["y"], BALL_RADIUS, 1.0, 0.0, 0.0, 0.0)

    def reset_objects(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        x = float(options.get("ball_x", self.placement["x"]))
        y = float(options.get("ball_y", self.placement["y"]))
        self.data.qpos[self._ball_qpos:self._ball_qpos + 7] = (x, y, BALL_RADIUS, 1.0, 0.0, 0.0, 0.0)
        self.data.qvel[self._ball_qvel:self._ball_qvel + 6] = 0.0

    def object_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        data = self.data if data is None else data
        return data.xpos[self._ball][:2].copy()
