"""How a simulated participant goes about the household task under Ours: for the current subtask, what the
simulated human aims at, in which of the two latent spaces, and when to press the gripper.

The two spaces are the decoders in toggle order: the first learned with the hand free (``ula run household``), the
second for the cup, either with the cup in the hand (``ula run household-carry``) or from the table to the bin, its
grasp included (``ula run household-cup``; docs/method.md, "Household"). The cup's grasp is reached in the second
space where it was made for ``household-cup``, else in the first (:func:`grasp_space`). The steps:

a. each clutter cube not yet cleared: the cube 13 cm along x from its start spot, away from the bowl (subtask a
   needs 10 cm), the hand at the cube (first space);
b. the bowl's y to 4 cm past subtask b's line, the hand at the bowl (first space);
c. with the cup not in the hand: the fingertips to the cup's grasp site in the grasp space (the objective has no
   object entries; gripper opened first), the gripper pressed closed once they are within :data:`GRASP_AT` of it;
   with the cup in the hand: the second space, the cup's base 15 cm above the table;
d. the cup's mouth at the pour point, 15 cm above the bowl's rim, then, once within :data:`OVER` of it
   horizontally, the same with the cup tilted to 110 deg (the pour needs 100 deg);
e. the cup's base 15 cm above the bin's centre and upright, the gripper pressed open once within :data:`OVER` of it
   horizontally; while the let-go cup falls, nothing.

A cup lost from the hand before e is grasped again (step c's first part). The participant sees the scene as the
simulator has it (the grasp distance, whether the cup is held): a model with full knowledge, as in the other
trials.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ula.envs import TASKS, household
from ula.envs.household import HouseholdEnv
from ula.human import Objective
from ula.latent import DecoderFile
from ula.study.participants import Aim, Goals
from ula.teleop.devices import Action

GRASP_AT = 0.025
"""Fingertip-to-grasp-site distance (m) at which the participant presses the gripper closed (the weld takes
within :data:`ula.envs.household.GRASP_RADIUS`)."""
OVER = 0.04
"""Horizontal distance (m) of the mouth from the bowl's centre within which the participant starts tilting (the
pour counts within 5 cm), and of the cup from the bin's centre at which they let go (its inner half-side: 9 cm)."""
HIGH = 0.15
"""m: the held cup's height for carrying (its base above the table)."""
PULL_GOAL = household.PULLED_Y
"""m: the bowl's y aimed for (subtask b's line is at ``USER_EDGE_Y + PULLED``)."""

FIRST, CARRY = 0, 1
"""The two latent spaces, in toggle order."""


def grasp_space(decoders: Sequence[DecoderFile]) -> int:
    """The space in which the cup's grasp is reached: the second where its decoder was made for ``household-cup``
    (pre-trained to grasp), else the first (the hand-free space)."""
    cup = TASKS["household-cup"].env_id
    return CARRY if len(decoders) > CARRY and decoders[CARRY].env_id == cup else FIRST


def pour_aim(s: dict[str, float]) -> Aim:
    """Step d for the object state ``s`` (:meth:`HouseholdEnv.named_state`): the cup's mouth at the pour point
    (:data:`ula.envs.household.POUR_AT`, over the bowl's rim), then, once within :data:`OVER` of it horizontally,
    the same with the cup tilted to :data:`ula.envs.household.POUR_TO`."""
    mouth = ("mouth_dx", "mouth_dy", "mouth_dz")
    if np.hypot(s["mouth_dx"], s["mouth_dy"]) > OVER:
        return Aim(household.POUR_AT.copy(), Objective(mouth, reach_weight=0.0), CARRY, label="over bowl")
    return Aim(np.array([*household.POUR_AT, household.POUR_TO]), Objective((*mouth, "tilt"), reach_weight=0.0), CARRY,
               label="pour")


class HouseholdCoach:
    """The steps of the household task for a latent-action participant (see the module docstring).

    Args:
        env: the household env being driven (the cubes' start spots and how far they moved, the grasp, the bin:
            as the env measures them for its subtasks).
        grasp: the space in which the cup's grasp is reached (:func:`grasp_space`).
    """

    def __init__(self, env: HouseholdEnv, grasp: int = FIRST) -> None:
        self.env = env
        self.grasp = grasp

    def __call__(self, goals: Goals) -> Aim:
        env = self.env
        s = env.named_state()
        now = goals.current
        if now is None:
            return Aim(None)
        if now == "a":
            moved = env.clutter_moved()
            for cube, start in env.clutter_starts.items():
                if moved[cube] < household.CLEARED + 0.01:
                    away = env.away_from_bowl(start[0], s["bowl_x"])
                    return Aim(start + np.array([away * household.SHIFT, 0.0]),
                               Objective((f"{cube}_x", f"{cube}_y"), site=cube), FIRST, label=f"a {cube}")
            return Aim(None, label="a")
        if now == "b":
            return Aim(np.array([PULL_GOAL]), Objective(("bowl_y",), site="bowl"), FIRST, label="b")
        if not env.held:
            if now == "e" and env.info()["subtasks"]["d"] and env.cup_over_bin():
                return Aim(None, label="e falling")
            # Near the grasp the gripper is pressed: closed, it grasps; already closed (shut too far off), it
            # opens, to close again at the next look. Away from it a closed gripper is opened.
            near = env.grasp_distance() <= GRASP_AT
            press = (Action.GRIPPER,) if near or not env.gripper_open else ()
            return Aim(np.zeros(0), Objective((), site="cup_grasp", reach_weight=1.0), self.grasp, press,
                       label="grasp")
        if now == "c":
            return Aim(np.array([HIGH]), Objective(("cup_z",), reach_weight=0.0), CARRY, label="lift")
        if now == "d":
            return pour_aim(s)
        over_bin = np.hypot(s["cup_x"] - s["bin_x"], s["cup_y"] - s["bin_y"]) <= OVER
        return Aim(np.array([s["bin_x"], s["bin_y"], HIGH, 0.0]),
                   Objective(("cup_x", "cup_y", "cup_z", "tilt"), reach_weight=0.0), CARRY,
                   press=(Action.GRIPPER,) if over_bin else (), label="over bin")
