"""Decoders that ship with ula, one per task of the paper's comparison, so ``ula teleop TASK`` drives the arm right
after install (Household has none yet).

Each is the ``ours`` decoder of seed 0 of the ``default`` preset (``ula run TASK --seed 0``), copied from
``docs/results/default/TASK_s0/ours.pt``; how well each does is in that folder's README. User scenes have none.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ula.envs import registry


def bundled(env_id: str) -> Path | None:
    """The decoder file shipped for the task with Gymnasium id ``env_id``, or None."""
    task = registry.builtin(env_id)
    if task is None:
        return None
    path = Path(str(resources.files(__name__) / f"{task.name}.pt"))
    return path if path.is_file() else None
