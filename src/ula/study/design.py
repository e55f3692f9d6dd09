"""The user study's design: conditions, counterbalanced order, trials, and the questionnaire.

The paper's protocol, within subject: every participant does the task ``trials`` times with each condition, one
condition after the other; half of the participants start with Ours (participant index even), half with
End-Effector. The objects' placement changes between trials and is the same for both conditions (trial k of Ours
and trial k of End-Effector use the same placement seed). Before each condition the participant may practise (up
to ``practice_s``, placement not one of the trials'). After each condition they answer the questionnaire: six
scales of 7-point Likert items (1 strongly disagree .. 7 strongly agree), two items per scale, the second phrased
the other way round (reverse-scored: 8 - answer), so a scale's reliability can be checked (Cronbach's alpha).
"""

from __future__ import annotations

from dataclasses import dataclass

from ula.errors import ConfigError
from ula.settings import Positive, PositiveFloat, Seed, settings

CONDITIONS = ("ours", "end-effector")
"""The study's conditions: learned latent actions (two latent spaces, toggled) and the End-Effector baseline."""

MAPPING_OF = {"ours": "latent", "end-effector": "end-effector"}
"""The teleop mapping (``SessionConfig.mode``) of each condition."""

LIKERT_POINTS = 7

QUESTIONNAIRE: dict[str, tuple[str, str]] = {
    "helpful": ("The robot helped me do the task.", "The robot got in my way."),
    "easy": ("It was easy to control the robot.", "Controlling the robot took a lot of effort."),
    "understand": ("The robot understood what I wanted to do.", "The robot did things I did not want."),
    "intuitive": ("The controls were intuitive.", "I had to think hard about which input to give."),
    "smooth": ("The robot moved smoothly.", "The robot's motion was jerky."),
    "prefer": ("I would like to use this control mode again.", "I would rather use the other control mode."),
}
"""Per scale: (item phrased positively, item phrased negatively: reverse-scored)."""


@settings
class StudyDesign:
    """How many participants, trials and placements a study has."""

    participants: Positive = 10
    """Number of participants (the paper's 10)."""
    trials: Positive = 2
    """Trials per condition (the paper's 2)."""
    practice_s: PositiveFloat = 300.0
    """Practice allowed before each condition, s (the paper's 5 minutes)."""
    trial_s: PositiveFloat = 300.0
    """A trial not finished after this long ends as not completed, s."""
    placement_seed: Seed = 0
    """Trial k's placement is drawn with seed ``placement_seed + k``, the same under both conditions; practice
    uses ``placement_seed + 1000``."""


@settings
class StudyTag:
    """What a session log is within a study (its header's ``study`` entry, read by ``ula study analyze``)."""

    participant: str
    """Participant id, e.g. "P01"."""
    condition: str
    """One of :data:`CONDITIONS`."""
    trial: Positive = 1
    """1-based trial number within the condition."""
    practice: bool = False
    """A practice run (left out of the analysis)."""

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            raise ConfigError(f"unknown condition '{self.condition}'; conditions: {', '.join(CONDITIONS)}")
        participant_index(self.participant)


@dataclass(frozen=True)
class Trial:
    """One trial of one participant.

    Attributes:
        participant: participant id, e.g. "P01".
        condition: one of :data:`CONDITIONS`.
        trial: 1-based trial number within the condition.
        order: 1-based position among the participant's trials (practice not counted).
        placement_seed: seed of the objects' placement (equal across conditions for the same ``trial``).
    """

    participant: str
    condition: str
    trial: int
    order: int
    placement_seed: int

    def tag(self) -> StudyTag:
        return StudyTag(self.participant, self.condition, self.trial)


def participant_id(index: int) -> str:
    """The id of participant ``index`` (0-based): "P01", "P02", ..."""
    return f"P{index + 1:02d}"


def participant_index(pid: str) -> int:
    """The 0-based index of a participant id made by :func:`participant_id`."""
    if len(pid) < 2 or pid[0] != "P" or not pid[1:].isdigit() or int(pid[1:]) < 1:
        raise ConfigError(f"participant ids are P01, P02, ...; got '{pid}'")
    return int(pid[1:]) - 1


def condition_order(index: int) -> tuple[str, str]:
    """Counterbalancing: even-indexed participants start with Ours, odd ones with End-Effector."""
    return CONDITIONS if index % 2 == 0 else CONDITIONS[::-1]


def schedule(design: StudyDesign, index: int) -> list[Trial]:
    """The trials of participant ``index`` in the order they are done."""
    pid = participant_id(index)
    out: list[Trial] = []
    for condition in condition_order(index):
        for k in range(1, design.trials + 1):
            out.append(Trial(pid, condition, k, len(out) + 1, design.placement_seed + k))
    return out


def practice_seed(design: StudyDesign) -> int:
    """Placement seed of the practice runs (none of the trials' placements)."""
    return design.placement_seed + 1000
