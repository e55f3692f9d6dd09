"""Every task once, as data: what a stage, a report or a tool needs to know about it without compiling its model.

A :class:`TaskInfo` names a task's Gymnasium id and class, its latent size, the unit and meaning of its state
error, its evaluation goals and starts, the bins its dataset coverage is counted in, the weight of its reward's
reach term, whether scripted demonstrators exist for it and where it sits in the paper's comparison. The
built-in tasks are :data:`TASKS`; a user scene's entry comes from its spec file (:func:`task`). The environment
classes read their entry from here, and a test checks each entry against its compiled model.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from ula.envs import robot, scene_spec
from ula.errors import EnvironmentSpecError

MAX_JOINT_SPEED = 1.0
"""Bound of every task's action space per joint, rad/s (below the Panda's limits; ``PandaTaskEnv``'s default)."""


@dataclass(frozen=True)
class TaskInfo:
    """The static facts of one task."""

    name: str
    """Short name on the command line and in paths (``ula run opening``)."""
    env_id: str
    """Gymnasium id."""
    entry_point: str
    """``module:Class`` of the environment."""
    latent_dim: int
    """Size of the latent action z (the joystick axes it takes)."""
    unit: str
    """Unit of the state error: "m" or "rad" ("" where a user scene does not say)."""
    error: str
    """What the state error measures."""
    goals: tuple[tuple[float, ...], ...]
    """Goal object states of the evaluation, over the entries the error uses."""
    starts: tuple[dict[str, float], ...] = ({},)
    """Reset options of the evaluation's initial object states (``{}``: the placement's default)."""
    coverage_edges: tuple[float, ...] = ()
    """Histogram bins of the first error entry, in which a dataset's coverage is counted."""
    reach_weight: float = 1.0
    """Weight of the reach term in this task's intrinsic reward (``reward.distance_weight``; 1 in the paper),
    which the presets take unless they set it. Tasks whose entropy term rewards moving the hand anywhere (the
    hand's own position in Reaching, the cup's mouth in Pouring), or where the hand must stay at a small object
    to move it (the ball in Pushing), need a stronger pull back to the objects (docs/method.md)."""
    deterministic_rollouts: bool | None = None
    """Whether this task's dataset takes SAC's mean actions (``rollout.deterministic``), which the presets take
    unless they set it; None: the preset's. Reaching, Pouring and Pushing sample them: Reaching's "object" is the hand
    itself, and rollouts of mean actions can pass a cup a few centimetres off in every episode; Pouring's cup is
    welded to the hand; sampling moves Pushing's ball in more of the steps (docs/method.md)."""
    demonstrator: bool = False
    """Whether scripted demonstrators exist (``ula.demos.tasks.SCRIPTS[name]``)."""
    comparison: str = ""
    """Place in the paper's comparison: "main" (its Fig. 3), "followup" (Reaching, its Fig. 4) or "" (none)."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the environment class (a user scene's spec path)."""
    drives: str = ""
    """Gymnasium id of another task whose scene this one's decoders also drive (same state layout): a latent
    space pre-trained on one phase of that task ("" where none)."""

    def show(self, error: float) -> str:
        """A state error written in its unit for people: metres in cm, radians in rad, unitless as it is."""
        if self.unit == "m":
            return f"{error * 100:.2f} cm"
        if self.unit == "rad":
            return f"{error:.3f} rad"
        return f"{error:.4f}" + (f" {self.unit}" if self.unit else "")

    @property
    def qd_limit(self) -> np.ndarray:
        """The action space's bound per joint, rad/s."""
        return robot.velocity_limit(MAX_JOINT_SPEED)


def _edges(edges: np.ndarray) -> tuple[float, ...]:
    return tuple(float(e) for e in edges)


TASKS: dict[str, TaskInfo] = {t.name: t for t in (
    TaskInfo("opening", "ula/Opening-v0", "ula.envs.opening:OpeningEnv", latent_dim=1, unit="m",
             error="drawer opening", goals=((0.06,), (0.14,), (0.22,)),
             starts=({"opening": 0.0}, {"opening": 0.125}),  # closed and half-open
             coverage_edges=_edges(np.linspace(0.0, 0.25, 6)),  # 5 cm over the drawer's travel
             demonstrator=True, comparison="main"),
    TaskInfo("pouring", "ula/Pouring-v0", "ula.envs.pouring:PouringEnv", latent_dim=1, unit="m",
             error="cup lip height and mouth above the bowl",
             # The mouth 8 cm above the centre of the bowl's rim, the cup tilted past horizontal so that its
             # mouth is 3 cm below its base (tilt arccos(-0.3) = 107 deg).
             goals=((-0.03, 0.0, 0.0, 0.08),),
             coverage_edges=_edges(np.linspace(-0.10, 0.10, 9)),  # lip height, upside down to upright
             reach_weight=5.0, deterministic_rollouts=False, demonstrator=True, comparison="main"),
    TaskInfo("scooping", "ula/Scooping-v0", "ula.envs.scooping:ScoopingEnv", latent_dim=1, unit="rad",
             error="lid angle", goals=((0.4,), (0.8,), (1.2,)),
             starts=({"lid_angle": 0.0}, {"lid_angle": 0.9}),  # closed and about half open
             coverage_edges=_edges(np.append(np.arange(0.0, 1.9, 0.2), 1.9)),  # 0.2 rad (the last 0.1)
             demonstrator=True, comparison="main"),
    TaskInfo("pushing", "ula/Pushing-v0", "ula.envs.pushing:PushingEnv", latent_dim=2, unit="m",
             error="ball position", goals=((0.68, 0.0), (0.52, 0.24), (0.52, -0.24)),  # far, left, right
             coverage_edges=_edges(np.linspace(0.3, 0.8, 11)),  # the ball's x over the table in reach
             reach_weight=10.0, deterministic_rollouts=False, demonstrator=True, comparison="main"),
    TaskInfo("reaching", "ula/Reaching-v0", "ula.envs.reaching:ReachingEnv", latent_dim=1, unit="m",
             error="end-effector to the cup's target", goals=((-0.2, 0.0, 0.0), (0.0, 0.0, 0.0), (0.2, 0.0, 0.0)),
             coverage_edges=_edges(np.linspace(-0.3, 0.3, 13)),  # the hand along the row; cups at -0.2, 0, 0.2 m
             reach_weight=10.0, deterministic_rollouts=False, demonstrator=True, comparison="followup"),
    # The user study's multi-object task (not in the comparison). Its success is the five latched subtasks in
    # ``info``; the state error is the bowl's y (the user sits at -y), with one goal: the bowl pulled 7 cm into
    # the user's side (subtask b holds from y = -0.15 m).
    TaskInfo("household", "ula/Household-v0", "ula.envs.household:HouseholdEnv", latent_dim=2, unit="m",
             error="bowl y (toward the user at -y)", goals=((-0.22,),),
             coverage_edges=_edges(np.linspace(-0.30, 0.10, 9)),  # the bowl's y: 5 cm from the user's side out
             reach_weight=5.0),
    # Household's second latent space: pre-trained with the cup in the hand, for carrying, pouring and dropping.
    # The state error is the cup's mouth relative to the bowl's rim, with one goal: the pour point 15 cm above its
    # centre (ula.envs.household.POUR_AT).
    TaskInfo("household-carry", "ula/HouseholdCarry-v0", "ula.envs.household:HouseholdCarryEnv", latent_dim=2,
             unit="m", error="cup mouth relative to the bowl's rim", goals=((0.0, 0.0, 0.15),),
             coverage_edges=_edges(np.linspace(-0.40, 0.40, 9)),  # the mouth's x offset from the bowl, 10 cm bins
             reach_weight=5.0, drives="ula/Household-v0"),
    # Household's cup from the table to the bin, the grasp included (the gripper closes by itself at the grasp
    # in pre-training); the state error and goal are household-carry's.
    TaskInfo("household-cup", "ula/HouseholdCup-v0", "ula.envs.household:HouseholdCupEnv", latent_dim=2,
             unit="m", error="cup mouth relative to the bowl's rim", goals=((0.0, 0.0, 0.15),),
             coverage_edges=_edges(np.linspace(-0.40, 0.40, 9)), reach_weight=5.0, drives="ula/Household-v0"),
)}
"""The built-in tasks, in the paper's order."""


def builtin(key: str) -> TaskInfo | None:
    """The built-in task of a name or Gymnasium id (any case), or None."""
    key = key.lower()
    return TASKS.get(key) or next((t for t in TASKS.values() if t.env_id.lower() == key), None)


def drives(decoder_env_id: str, env_id: str) -> bool:
    """Whether a decoder made for ``decoder_env_id`` may drive ``env_id``: the same task, or one whose ``drives``
    names it."""
    made_for = builtin(decoder_env_id)
    return decoder_env_id == env_id or (made_for is not None and made_for.drives == env_id)


def in_comparison(part: str) -> tuple[str, ...]:
    """Names of the built-in tasks in a part of the paper's comparison ("main", "followup")."""
    return tuple(t.name for t in TASKS.values() if t.comparison == part)


def unknown(name: str) -> EnvironmentSpecError:
    """The error for a name that is neither a built-in task nor a scene path."""
    known = ", ".join(sorted(TASKS))
    return EnvironmentSpecError(f"unknown environment '{name}'; known environments: {known}; or give the path of a "
                                "scene directory or spec file (docs/environments.md)")


def task(name: str | os.PathLike) -> TaskInfo:
    """The entry of a built-in task (name or Gymnasium id) or of a user scene (its directory, spec file or
    registered id); raises :class:`ula.errors.EnvironmentSpecError` if neither."""
    found = builtin(str(name))
    if found is not None:
        return found
    name = str(name)
    if name.startswith(scene_spec.ID_PREFIX) and name in gym.registry:  # a scene registered in this process
        name = gym.registry[name].kwargs["spec_path"]
    elif not scene_spec.looks_like_scene(name):
        raise unknown(name)
    # The spec's fields alone: the scene's model is checked where it is made.
    return scene_task(scene_spec.read_fields(scene_spec.spec_file(name)))


def scene_task(fields: dict[str, Any]) -> TaskInfo:
    """The entry of a user scene from its validated spec fields (:func:`ula.envs.scene_spec.read_fields`)."""
    s = fields
    return TaskInfo(s["name"], scene_spec.ID_PREFIX + s["name"] + "-v0", "ula.envs.scene_env:SceneEnv",
                    latent_dim=s["latent_dim"], unit=s["unit"], error=", ".join(s["error"]), goals=s["goals"],
                    starts=s["starts"], coverage_edges=s["coverage_edges"], reach_weight=s["reach_weight"],
                    kwargs={"spec_path": str(s["path"])})
