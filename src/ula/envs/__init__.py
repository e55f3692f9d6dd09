"""Gymnasium environments: a Franka Panda and the objects of each task."""

from __future__ import annotations

import gymnasium as gym

from ula.envs.base import PandaTaskEnv, StateLayout
from ula.envs.opening import OpeningEnv
from ula.errors import EnvironmentSpecError

EPISODE_STEPS = 100  # 10 s at 10 Hz

ENVIRONMENTS: dict[str, str] = {"opening": "ula/Opening-v0"}

for _name, _id in ENVIRONMENTS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=f"ula.envs:{_name.capitalize()}Env", max_episode_steps=EPISODE_STEPS)


def env_id(name: str) -> str:
    """Gymnasium id of a task name such as ``"opening"``; raises if the task is unknown."""
    key = name.lower()
    if key in ENVIRONMENTS:
        return ENVIRONMENTS[key]
    if key in {v.lower() for v in ENVIRONMENTS.values()}:
        return next(v for v in ENVIRONMENTS.values() if v.lower() == key)
    known = ", ".join(sorted(ENVIRONMENTS))
    raise EnvironmentSpecError(f"unknown environment '{name}'; known environments: {known}")


def make(name: str, **kwargs) -> gym.Env:
    """Make a registered task environment (wrapped in its time limit) by task name or Gymnasium id."""
    return gym.make(env_id(name), **kwargs)


__all__ = ["ENVIRONMENTS", "EPISODE_STEPS", "OpeningEnv", "PandaTaskEnv", "StateLayout", "env_id", "make"]
