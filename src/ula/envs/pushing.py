"""Pushing: push a ball to places on the table (scene: docs/environments.md)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from ula.envs.base import PandaTaskEnv
from ula.envs.robot import ASSETS

BALL_RADIUS = 0.03  # m
# p(M): the ball's start spot on the table (m, robot base frame), drawn per episode.
PLACEMENT_RANGE = {"x": (0.42, 0.56), "y": (-0.10, 0.10)}
# Goal locations of the ball centre (m): far, left, right; at least 10 cm from every start spot.
GOAL_POSITIONS = ((0.68, 0.0), (0.52, 0.24), (0.52, -0.24))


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
    latent_dim = 2
    reach_weight = 5.0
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

    def goals(self) -> list[np.ndarray]:
        return [np.array(g) for g in GOAL_POSITIONS]

    def coverage_edges(self) -> np.ndarray:
        """5 cm bins of the ball's x over the table in reach (0.3 to 0.8 m)."""
        return np.linspace(0.3, 0.8, 11)

    def start_options(self) -> list[dict[str, Any]]:
        """Initial object states used for evaluation: the ball at the placement's spot (the only one)."""
        return [{}]
