"""The user study with real participants (``ula study session``): one person's whole session, step by step.

A participant does, in their counterbalanced order (:func:`ula.study.design.schedule`), for each condition:
instructions (what the stick and buttons do under it, and the task), practice (up to ``practice_s``, in the practice
placement; quit ends it early; not repeated on a resume once done), the trials (each a real-time teleop session in
the trial's placement, the same under both conditions; it ends ``completed`` when the task's goals are reached, by
the experimenter's quit key, or after ``trial_s``), then the questionnaire for that condition, asked on the
terminal item by item.

Output, in the layout of the simulated study (:mod:`ula.study.simulate`) so ``ula study analyze`` reads both:

- ``STUDY/logs/<pid>/<order>-<condition>-<trial>.jsonl``: a trial's session log, renamed into place when the trial
  has ended (a trial cut off by Ctrl-C or a closed viewer keeps its log as ``*.jsonl.interrupted`` and is redone);
- ``STUDY/logs/<pid>/practice-<condition>.jsonl``: a practice run, tagged ``practice`` (the analysis skips it);
- ``STUDY/likert.csv``: the answers, one row each (:data:`ula.study.analyze.LIKERT_COLUMNS`), the whole file
  rewritten atomically after every answer, so a crash loses no finished answer;
- ``STUDY/design.json``: the design and the settings that shape a trial, written at first use; a session with
  other settings into the same folder is refused.

A session that stops (Ctrl-C, a closed viewer, end of input) is resumed by running the same command again: it goes
on at the first trial or questionnaire item not finished; finished trials are never redone.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from ula import envs
from ula.errors import ArtifactError, ConfigError
from ula.files import write_json_atomic, write_text_atomic
from ula.settings import plain, settings
from ula.study.analyze import LIKERT_COLUMNS
from ula.study.design import (
    CONDITIONS,
    LIKERT_POINTS,
    MAPPING_OF,
    QUESTIONNAIRE,
    StudyDesign,
    StudyTag,
    Trial,
    condition_order,
    participant_index,
    practice_seed,
    schedule,
)
from ula.study.participants import Goals
from ula.study.simulate import trial_path, trial_scene, trial_task
from ula.teleop.backend import RobotState
from ula.teleop.devices import InputDevice
from ula.teleop.session import SessionConfig, teleop

FINISHED = ("completed", "quit", "duration", "max_steps")
"""End reasons of a run that counts as done; any other (Ctrl-C, a closed viewer) stops the session for a resume."""

CONDITION_HELP = {
    "ours": "the stick moves the robot the way the learned controller makes of it: push it toward what you want "
            "the task to do next. The toggle button switches between its two ways of moving (if it has two).",
    "end-effector": "the stick moves the robot's hand: left/right and forward/back. The toggle button switches to "
                    "up/down, then to turning the hand, then back to left/right and forward/back.",
}
"""What the stick and the toggle button do under each condition, as the participant is told."""
BUTTON_HELP = ("Buttons: toggle (RB on the gamepad, Tab on the keyboard), gripper (A / G), stop (B / Space), "
               "reset the scene (BACK / R), quit (START / Esc): quit ends practice, and the experimenter uses it to "
               "end a trial.")


@settings
class StudySession:
    """One participant's session of a real study."""

    participant: str
    """Participant id, "P01", "P02", ... (its index sets the order of the conditions)."""
    env: str = "opening"
    """Task name (one with a study trial, :data:`ula.study.simulate.TRIAL_TASKS`)."""
    design: StudyDesign = field(default_factory=StudyDesign)
    """Trials per condition, practice and trial time limits, placement seed."""
    decoders: tuple[Path, ...] = ()
    """Decoders of Ours, toggled in this order (none: the one that ships for the task)."""
    session: SessionConfig = field(default_factory=lambda: SessionConfig(log_dir=None))
    """Device, viewer, stick, end-effector and loop settings of every run; its env, mode, decoders, seed, reset
    options, study tag and duration are set per run."""

    def __post_init__(self) -> None:
        participant_index(self.participant)
        trial_task(self.env)

    def decoder_files(self) -> tuple[Path, ...]:
        """The decoders of Ours: those given, or the one that ships for the task."""
        return SessionConfig(decoders=self.decoders).decoder_files(envs.env_id(self.env))

    def record(self) -> dict[str, Any]:
        """What ``design.json`` holds: every setting that shapes a trial (not the device or the viewer)."""
        design = {k: v for k, v in asdict(self.design).items() if k != "participants"}
        loop = {k: v for k, v in asdict(self.session.loop).items() if k not in ("duration_s", "max_steps")}
        return plain({"format": "ula-study", "env": envs.registry.task(self.env).name, "design": design,
                       "decoders": self.decoder_files(), "stick": asdict(self.session.stick),
                       "ee": asdict(self.session.ee), "loop": loop})


@dataclass(frozen=True)
class Step:
    """One run of a participant's session.

    Attributes:
        kind: "practice" or "trial".
        condition: one of :data:`ula.study.design.CONDITIONS`.
        path: where its log goes.
        trial: the trial (None for practice).
    """

    kind: str
    condition: str
    path: Path
    trial: Trial | None = None


@dataclass
class SessionOutcome:
    """What one call of :func:`run_participant` did.

    Attributes:
        participant: the participant id.
        finished: every trial and answer of the participant is now written.
        ran: the runs finished in this call, as "practice ours", "trial 2 (end-effector 1)", ...
        stopped: where the session stopped when it did not finish ("" when it did).
    """

    participant: str
    finished: bool
    ran: list[str] = field(default_factory=list)
    stopped: str = ""


DeviceFactory = Callable[[Step], InputDevice | None]
"""Given a run, the input device to use (None: the one the session settings name)."""


def practice_path(study: Path, pid: str, condition: str) -> Path:
    """Where a participant's practice log of ``condition`` goes."""
    return Path(study) / "logs" / pid / f"practice-{condition}.jsonl"


def likert_path(study: Path) -> Path:
    """The study's questionnaire answers."""
    return Path(study) / "likert.csv"


def questionnaire_items() -> list[tuple[str, int, bool, str]]:
    """The questionnaire in the order it is asked: (scale, item 1|2, reversed, text)."""
    return [(scale, k + 1, k == 1, text) for scale, texts in QUESTIONNAIRE.items() for k, text in enumerate(texts)]


def answered(study: Path) -> set[tuple[str, str, str, int]]:
    """The (participant, condition, scale, item) keys of the answers in the study's ``likert.csv``."""
    path = likert_path(study)
    if not path.exists():
        return set()
    with path.open(encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != LIKERT_COLUMNS:
            raise ArtifactError(f"{path} is not a questionnaire file of this study (columns "
                                f"{','.join(LIKERT_COLUMNS)}); move it away or use another --out")
        try:
            return {(r["participant"], r["condition"], r["scale"], int(r["item"])) for r in reader}
        except (TypeError, ValueError) as exc:
            raise ArtifactError(f"{path} has a row whose item is not 1 or 2; fix or move the file") from exc


def append_answer(study: Path, row: dict[str, Any]) -> None:
    """Append one answer to ``likert.csv``: the whole file is rewritten atomically (never half a row)."""
    path = likert_path(study)
    old = path.read_text(encoding="utf-8") if path.exists() else ""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=LIKERT_COLUMNS, lineterminator="\n")
    if not old:
        writer.writeheader()
    writer.writerow(row)
    write_text_atomic(path, old + buf.getvalue())


def check_design(config: StudySession, study: Path) -> None:
    """Write ``design.json`` at a study folder's first use; refuse a folder made with other settings."""
    path = Path(study) / "design.json"
    record = config.record()
    if path.exists():
        try:
            made = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ArtifactError(f"{path} is corrupt; restore it or use another --out") from exc
        if made != record:
            changed = sorted(k for k in {*made, *record} if made.get(k) != record.get(k))
            raise ConfigError(f"{study} holds a study made with other settings ({', '.join(changed)} differ from "
                              "design.json); use the same settings or another --out")
        return
    write_json_atomic(path, record)


def ask_questionnaire(study: Path, pid: str, condition: str, items: list[tuple[str, int, bool, str]],
                      ask: Callable[[str], str], say: Callable[[str], None]) -> None:
    """Ask ``items`` (of :func:`questionnaire_items`) about ``condition``, each until the answer is a whole number
    1..7, and append every answer to ``likert.csv`` as soon as it is given."""
    every = questionnaire_items()
    say(f"Questionnaire about {condition}: 1 = strongly disagree .. {LIKERT_POINTS} = strongly agree.")
    for scale, item, reversed_, text in items:
        prompt = f"[{every.index((scale, item, reversed_, text)) + 1}/{len(every)}] {text} (1-{LIKERT_POINTS}): "
        while not ((answer := ask(prompt).strip()).isdigit() and 1 <= int(answer) <= LIKERT_POINTS):
            say(f"Please answer with a whole number from 1 to {LIKERT_POINTS}.")
        append_answer(study, {"participant": pid, "condition": condition, "scale": scale, "item": item,
                              "reversed": int(reversed_), "response": int(answer)})


def run_participant(config: StudySession, study: Path, ask: Callable[[str], str] = input,
                    say: Callable[[str], None] = print, device: DeviceFactory | None = None) -> SessionOutcome:
    """Take one participant through the study (or the part not yet done) and write what the analysis reads.

    Args:
        config: the participant and the study's settings.
        study: the study folder (see the module docstring for its layout).
        ask: reads one line of input after a prompt (``input``; tests feed answers).
        say: shows one message (``print``).
        device: the input device of each run (None: the device the session settings name).

    Returns:
        What was done; ``finished`` is False when the session stopped early (run it again to go on).

    Raises:
        ConfigError: the participant has already finished, or the folder holds a study with other settings.
    """
    study = Path(study)
    pid = config.participant
    index = participant_index(pid)
    task = trial_task(config.env)
    trials = schedule(config.design, index)
    items = questionnaire_items()
    done_trials = {t.order for t in trials if trial_path(study, t).exists()}
    have = answered(study)
    todo = {c: [it for it in items if (pid, c, it[0], it[1]) not in have] for c in condition_order(index)}
    if len(done_trials) == len(trials) and not any(todo.values()):
        raise ConfigError(f"{pid} has finished the study in {study} (every trial and answer is there); "
                          "give the next participant's id")
    check_design(config, study)
    decoders = config.decoder_files()
    scratch = envs.make(envs.env_id(config.env)).unwrapped  # placements and the goals' state layout
    outcome = SessionOutcome(pid, finished=False)
    where = ""
    try:
        for n, condition in enumerate(condition_order(index), 1):
            mine = [t for t in trials if t.condition == condition]
            if all(t.order in done_trials for t in mine) and not todo[condition]:
                continue
            session = replace(config.session, env=config.env, mode=MAPPING_OF[condition],
                              decoders=decoders if MAPPING_OF[condition] == "latent" else (), log_dir=None)
            say(f"\n== {pid}, part {n} of {len(CONDITIONS)}: {condition} ==")
            if not all(t.order in done_trials for t in mine):
                say(f"{CONDITION_HELP[condition]}\n{BUTTON_HELP}\nThe task: {task.instruction}.")
            step = Step("practice", condition, practice_path(study, pid, condition))
            if not step.path.exists() and not any(t.order in done_trials for t in mine):
                where = f"practice {condition}"
                ask(f"Practice: up to {config.design.practice_s:g} s, quit when ready. Press Enter to start. ")
                options, _ = trial_scene(scratch, task, practice_seed(config.design))
                run = replace(session, seed=practice_seed(config.design), reset_options=options,
                              study=asdict(StudyTag(pid, condition, 1, practice=True)),
                              loop=replace(session.loop, duration_s=config.design.practice_s))
                if not _run(run, step, say, device, None):
                    outcome.stopped = where
                    return outcome
                outcome.ran.append(where)
            for t in mine:
                if t.order in done_trials:
                    continue
                where = f"trial {t.order} ({condition} {t.trial})"
                ask(f"Trial {t.trial} of {len(mine)} ({condition}). Press Enter to start. ")
                options, goals = trial_scene(scratch, task, t.placement_seed)
                run = replace(session, seed=t.placement_seed, reset_options=options, study=asdict(t.tag()),
                              loop=replace(session.loop, duration_s=config.design.trial_s))
                if not _run(run, Step("trial", condition, trial_path(study, t), t), say, device, _reached(goals)):
                    outcome.stopped = where
                    return outcome
                outcome.ran.append(where)
            where = f"questionnaire {condition}"
            if todo[condition]:
                ask_questionnaire(study, pid, condition, todo[condition], ask, say)
                outcome.ran.append(where)
    except (KeyboardInterrupt, EOFError):
        outcome.stopped = where or "the start"
        return outcome
    finally:
        scratch.close()
    outcome.finished = True
    say(f"{pid} has finished. Thank you!")
    return outcome


def _reached(goals: Goals) -> Callable[[RobotState], bool]:
    """The ``done`` check of a trial: True once its goals are reached, in order."""
    return lambda state: goals.update(state.obs, state.info)


def _run(config: SessionConfig, step: Step, say: Callable[[str], None], device: DeviceFactory | None,
         done: Callable[[RobotState], bool] | None) -> bool:
    """One practice or trial run; its log is renamed into place when it finished (True), kept aside otherwise."""
    partial = step.path.with_name(step.path.name + ".partial")
    partial.parent.mkdir(parents=True, exist_ok=True)
    result = teleop(config, announce=say, device=device(step) if device is not None else None, done=done,
                    log_path=partial)
    if result.reason in FINISHED:
        os.replace(partial, step.path)
        say(f"{step.kind} ended ({result.reason}) -> {step.path}")
        return True
    os.replace(partial, step.path.with_name(step.path.name + ".interrupted"))
    say(f"{step.kind} stopped ({result.reason}); it is run again when the session goes on")
    return False

