"""The simulated user study (``ula study run``): a seeded population drives the real teleop loop under both
conditions, with the study's counterbalanced order and trials, and writes the logs ``ula study analyze`` reads.

Every trial is a teleop session (``ula.teleop.loop.run_session``: the same mappings, safety layer and session log
as a person's, run as fast as the machine allows instead of in real time) in which a simulated participant
(:mod:`ula.study.participants`) is the input device. A trial is a sequence of goals for the task's object (e.g.
open the drawer, then close it part way); it ends ``completed`` when the last is reached, or after the design's
``trial_s``. Placements and start poses are those of the trial's placement seed, the same under both conditions.

Output: ``OUT/logs/<participant>/<order>-<condition>-<trial>.jsonl`` (finished trials are kept: a rerun goes on
where it stopped), ``OUT/study.json`` (settings and participants), ``OUT/analysis/`` (the report).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, field
from pathlib import Path
from typing import Any

import numpy as np

from ula import envs
from ula.envs import PandaTaskEnv
from ula.envs.household import SUBTASKS, HouseholdEnv
from ula.errors import ArtifactError, ConfigError
from ula.files import write_json_atomic
from ula.human import HumanConfig
from ula.settings import NonNegativeFloat, Seed, plain, settings
from ula.study.design import MAPPING_OF, StudyDesign, Trial, participant_id, schedule
from ula.study.household import HouseholdCoach, grasp_space
from ula.study.participants import (
    EndEffectorParticipant,
    Goals,
    GoalSequence,
    LatentParticipant,
    Participant,
    SimulatedStick,
    SubtaskSequence,
    population,
)
from ula.teleop.backend import SimBackend
from ula.teleop.devices import StickConfig
from ula.teleop.ee_control import EEConfig
from ula.teleop.loop import TeleopConfig, run_session
from ula.teleop.mappings import LatentMapping
from ula.teleop.session import SessionConfig, log_header, make_mapping
from ula.teleop.session_log import SessionLog


@settings
class TrialTask:
    """What a trial asks for in one environment."""

    start: dict[str, float] = field(default_factory=dict)
    """Reset options of the objects' start state."""
    goals: tuple[tuple[float, ...], ...] = ()
    """Goals of the object state (the task's error entries), in the order they are to be reached."""
    tolerance: NonNegativeFloat = 0.02
    """A goal counts as reached within this distance (the task's error unit)."""
    subtasks: tuple[str, ...] = ()
    """Instead of goals: the env's subtasks (``info()["subtasks"]``) to be done, in this order."""
    spaces: int = 1
    """Latent spaces a simulated participant drives under Ours (decoders, in toggle order)."""
    instruction: str = ""
    """The goals in words, as a participant is told them."""


TRIAL_TASKS: dict[str, TrialTask] = {
    "opening": TrialTask(start={"opening": 0.0}, goals=((0.22,), (0.06,)), tolerance=0.02,
                         instruction="open the closed drawer all the way, then push it back until about 6 cm "
                                     "stay open"),
    "pushing": TrialTask(goals=((0.68, 0.0), (0.52, 0.24)), tolerance=0.04,
                         instruction="push the ball away from the robot, then over to the left"),
    "household": TrialTask(subtasks=tuple(SUBTASKS), spaces=2,
                           instruction="push the two cubes out of the way, pull the bowl toward you, pick up the cup, "
                                       "pour it over the bowl, then drop it into the bin"),
}
"""The trial of each task that has one: open the closed drawer fully, then close it to 6 cm; push the ball far,
then to the left; the household task's five subtasks in order (two latent spaces: hand free, cup in the hand)."""


def trial_task(env: str) -> TrialTask:
    """The trial of task ``env`` (a name or Gymnasium id); a task without one is a :class:`ConfigError`."""
    name = envs.registry.task(env).name
    if name not in TRIAL_TASKS:
        raise ConfigError(f"no study trial defined for '{env}'; tasks with one: {', '.join(TRIAL_TASKS)}")
    return TRIAL_TASKS[name]


def trial_scene(env: PandaTaskEnv, task: TrialTask, placement_seed: int) -> tuple[dict[str, Any], Goals]:
    """A trial's reset options (the task's start state, the placement drawn with ``placement_seed``) and its goals
    (fresh: none reached yet). The simulated and the real study set up every trial through this."""
    placement = env.sample_placement(np.random.default_rng(placement_seed))
    goals: Goals = (SubtaskSequence(task.subtasks) if task.subtasks else
                    GoalSequence([np.array(g) for g in task.goals], env.layout.error_slice, task.tolerance))
    return {**task.start, "placement": placement}, goals


@settings
class SimulatedStudy:
    """Settings of a simulated study."""

    env: str = "opening"
    """Task name (one of :data:`TRIAL_TASKS`)."""
    design: StudyDesign = field(default_factory=StudyDesign)
    """Participants, trials per condition, trial time limit, placement seed."""
    decoders: tuple[Path, ...] = ()
    """Decoders of Ours, toggled in this order (none: the one that ships for the task)."""
    human: HumanConfig = field(default_factory=lambda: HumanConfig(detour=10))
    """How a participant picks z under Ours (``ula run``'s default simulated human)."""
    stick: StickConfig = field(default_factory=StickConfig)
    """The stick's deadband and scaling."""
    ee: EEConfig = field(default_factory=EEConfig)
    """End-Effector speeds."""
    seed: Seed = 0
    """Seed of the population and of the participants' stick noise."""

    def __post_init__(self) -> None:
        task = trial_task(self.env)
        if self.decoders and len(self.decoders) != task.spaces:
            raise ConfigError(f"the {self.env} trial's participants drive {task.spaces} latent space(s): give "
                              f"{task.spaces} --decoder (in toggle order), got {len(self.decoders)}")

    @property
    def task(self) -> TrialTask:
        return trial_task(self.env)

    def decoder_files(self) -> tuple[Path, ...]:
        """The decoders of the Ours condition: those given, or the one shipped for the task."""
        return SessionConfig(decoders=self.decoders).decoder_files(envs.env_id(self.env))


def trial_path(out: Path, trial: Trial) -> Path:
    """Where a trial's log goes."""
    return Path(out) / "logs" / trial.participant / f"{trial.order:02d}-{trial.condition}-{trial.trial}.jsonl"


def run_trial(study: SimulatedStudy, participant: Participant, index: int, trial: Trial, path: Path) -> Path:
    """Run one trial and write its log to ``path`` (renamed into place when the trial has ended)."""
    env_id = envs.env_id(study.env)
    task = study.task
    mode = MAPPING_OF[trial.condition]
    config = SessionConfig(env=study.env, mode=mode, decoders=study.decoder_files() if mode == "latent" else (),
                           viewer="none", log_dir=None, seed=trial.placement_seed, stick=study.stick, ee=study.ee,
                           loop=TeleopConfig(realtime=False, duration_s=study.design.trial_s), study=asdict(trial.tag()))
    env = envs.make(env_id, control_hz=config.loop.control_hz,
                    max_joint_speed=config.loop.safety.max_joint_speed).unwrapped
    options, goals = trial_scene(env, task, trial.placement_seed)
    placement = options["placement"]
    backend = SimBackend(env, options, seed=trial.placement_seed)
    seed = [study.seed, index, trial.order]
    mapping = make_mapping(config, backend)
    device: SimulatedStick
    if isinstance(mapping, LatentMapping):
        coach = (HouseholdCoach(env, grasp_space(mapping.decoders)) if isinstance(env, HouseholdEnv)
                 else None)
        device = LatentParticipant(participant, env, goals, study.stick, seed, mapping.decoders, study.human, coach)
    else:
        device = EndEffectorParticipant(participant, env, goals, study.stick, seed, study.ee)
    header = log_header(config, env_id, mapping, device)
    header.update(participant_model=participant.to_dict(), goals=[list(g) for g in task.goals],
                  subtasks=list(task.subtasks), tolerance=task.tolerance, placement=placement)
    partial = path.with_name(path.name + ".partial")
    log = SessionLog(partial, header)
    done: Callable[[Any], bool] = lambda state: goals.update(state.obs, state.info)
    try:
        result = run_session(backend, device, mapping, None, config.loop, log, on_tick=device.tick, done=done)
    finally:
        log.close()
        device.close()
        backend.close()
        env.close()
    if result.reason == "interrupted":  # Ctrl-C: the log stays partial, and the trial is run again on a resume
        raise KeyboardInterrupt
    os.replace(partial, path)
    return path


def run_study(study: SimulatedStudy, out: Path, progress: Callable[[str], None] = print) -> list[Path]:
    """Run every participant's trials in their counterbalanced order; returns the logs (finished ones are kept)."""
    out = Path(out)
    people = population(study.design.participants, study.seed)
    record = {"format": "ula-simulated-study", "settings": plain(asdict(study)),
              "participants": [p.to_dict() for p in people]}
    if (out / "study.json").exists():
        try:
            made = json.loads((out / "study.json").read_text())
        except json.JSONDecodeError as exc:
            raise ArtifactError(f"{out / 'study.json'} is corrupt; remove it or use another --out") from exc
        if made != record:
            raise ConfigError(f"{out} holds a study made with other settings (study.json); use another --out")
    write_json_atomic(out / "study.json", record)
    logs = []
    for index, participant in enumerate(people):
        for trial in schedule(study.design, index):
            path = trial_path(out, trial)
            if not path.exists():
                path.parent.mkdir(parents=True, exist_ok=True)
                run_trial(study, participant, index, trial, path)
                progress(f"study: {participant_id(index)} trial {trial.order} ({trial.condition} {trial.trial}) -> "
                         f"{path}")
            logs.append(path)
    if not logs:
        raise ArtifactError("the study has no trials")
    return logs

