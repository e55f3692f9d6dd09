"""Scripted demonstrators standing in for the study's participants (Teleop and Kinesthetic baselines).

See docs/demonstrations.md. The entry point is :func:`collect_demos`; the parts are
:mod:`ula.demos.tasks` (waypoints per environment), :mod:`ula.demos.participants` (how each simulated person
moves the arm); the kinematics are :mod:`ula.envs.arm`'s.
"""

from ula.demos.collect import (
                               DEFAULT_PAIRS,
                               KINDS,
                               N_PARTICIPANTS,
                               DemoDataset,
                               collect_demos,
                               dataset_name,
                               run_episode,
)
from ula.demos.participants import (
                               KinestheticParticipant,
                               TeleopParticipant,
                               kinesthetic_participants,
                               teleop_participants,
)
from ula.demos.tasks import SCRIPTS, Phase, Script

__all__ = [
    "DEFAULT_PAIRS", "KINDS", "N_PARTICIPANTS", "SCRIPTS", "DemoDataset", "KinestheticParticipant", "Phase", "Script",
    "TeleopParticipant", "collect_demos", "dataset_name", "kinesthetic_participants", "run_episode",
    "teleop_participants",
]
