"""Gymnasium environments: a Franka Panda and the objects of each task."""

from __future__ import annotations

import os

import gymnasium as gym

from ula.envs import scene_env, scene_spec
from ula.envs.base import PandaTaskEnv, StateLayout
from ula.envs.opening import OpeningEnv
from ula.envs.pouring import PouringEnv
from ula.envs.pushing import PushingEnv
from ula.envs.reaching import ReachingEnv
from ula.envs.scooping import ScoopingEnv
from ula.errors import EnvironmentSpecError

EPISODE_STEPS = 100  # 10 s at 10 Hz

ENVIRONMENTS: dict[str, str] = {
    "opening": "ula/Opening-v0",
    "pouring": "ula/Pouring-v0",
    "pushing": "ula/Pushing-v0",
    "reaching": "ula/Reaching-v0",
    "scooping": "ula/Scooping-v0",
}

for _name, _id in ENVIRONMENTS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=f"ula.envs:{_name.capitalize()}Env", max_episode_steps=EPISODE_STEPS)


def env_id(name: str | os.PathLike) -> str:
    """Gymnasium id of a task name such as ``"opening"``, or of a user scene given by the path of its directory or
    spec file (registered on first use, see :mod:`ula.envs.scene_env`); raises if neither."""
    name = str(name)
    key = name.lower()
    if key in ENVIRONMENTS:
        return ENVIRONMENTS[key]
    if key in {v.lower() for v in ENVIRONMENTS.values()}:
        return next(v for v in ENVIRONMENTS.values() if v.lower() == key)
    if name in gym.registry and name.startswith(scene_spec.ID_PREFIX):
        return name  # a user scene registered earlier in this process
    if scene_spec.looks_like_scene(name):
        return scene_env.register(name)
    known = ", ".join(sorted(ENVIRONMENTS))
    raise EnvironmentSpecError(f"unknown environment '{name}'; known environments: {known}; or give the path of a "
                               "scene directory or spec file (docs/environments.md)")


def make(name: str | os.PathLike, **kwargs) -> gym.Env:
    """Make a task environment (wrapped in its time limit) by task name, Gymnasium id or scene path."""
    return gym.make(env_id(name), **kwargs)


__all__ = [
    "ENVIRONMENTS", "EPISODE_STEPS", "OpeningEnv", "PandaTaskEnv", "PouringEnv", "PushingEnv", "ReachingEnv",
    "ScoopingEnv", "StateLayout", "env_id", "make",
]
