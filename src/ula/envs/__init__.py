"""Gymnasium environments: a Franka Panda and the objects of each task."""

from __future__ import annotations

import os

import gymnasium as gym

from ula.envs import registry, scene_env, scene_spec
from ula.envs.base import CONTROL_HZ, EPISODE_STEPS, PandaTaskEnv, StateLayout
from ula.envs.household import HouseholdCarryEnv, HouseholdCupEnv, HouseholdEnv
from ula.envs.opening import OpeningEnv
from ula.envs.pouring import PouringEnv
from ula.envs.pushing import PushingEnv
from ula.envs.reaching import ReachingEnv
from ula.envs.registry import TASKS, TaskInfo
from ula.envs.scooping import ScoopingEnv

for _task in TASKS.values():
    if _task.env_id not in gym.registry:
        gym.register(id=_task.env_id, entry_point=_task.entry_point, max_episode_steps=EPISODE_STEPS)


def env_id(name: str | os.PathLike) -> str:
    """Gymnasium id of a task name such as ``"opening"``, or of a user scene given by the path of its directory or
    spec file (registered on first use, see :mod:`ula.envs.scene_env`); raises if neither."""
    name = str(name)
    task = registry.builtin(name)
    if task is not None:
        return task.env_id
    if name in gym.registry and name.startswith(scene_spec.ID_PREFIX):
        return name  # a user scene registered earlier in this process
    if not scene_spec.looks_like_scene(name):
        raise registry.unknown(name)
    return scene_env.register(name)


def make(name: str | os.PathLike, **kwargs) -> gym.Env:
    """Make a task environment (wrapped in its time limit) by task name, Gymnasium id or scene path."""
    return gym.make(env_id(name), **kwargs)


__all__ = [
    "CONTROL_HZ", "EPISODE_STEPS", "TASKS", "HouseholdCarryEnv", "HouseholdCupEnv", "HouseholdEnv", "OpeningEnv",
    "PandaTaskEnv", "PouringEnv", "PushingEnv", "ReachingEnv", "ScoopingEnv", "StateLayout", "TaskInfo", "env_id",
    "make",
]
