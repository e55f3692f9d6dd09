"""The study protocol with real participants, driven headlessly: scripted devices stand in for the gamepad, a
list of answers for the terminal; what it writes is read back by the study's analysis."""

from __future__ import annotations

import io
import itertools
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
from dataclasses import asdict

import pytest

from ula.cli import main
from ula.errors import ConfigError
from ula.study import analyze, simulate
from ula.study.design import QUESTIONNAIRE, StudyDesign, condition_order, schedule
from ula.study.protocol import (
    Step,
    StudySession,
    check_design,
    likert_path,
    practice_path,
    questionnaire_items,
    run_participant,
)
from ula.teleop.devices import Action, ScriptedDevice
from ula.teleop.loop import TeleopConfig
from ula.teleop.session import SessionConfig
from ula.teleop.session_log import read_log

DESIGN = StudyDesign(trials=2, practice_s=0.3, trial_s=0.5)
HEADLESS = SessionConfig(viewer="none", log_dir=None, loop=TeleopConfig(realtime=False))
N_ITEMS = len(QUESTIONNAIRE) * 2


def config(pid: str = "P02", design: StudyDesign = DESIGN) -> StudySession:
    return StudySession(participant=pid, env="opening", design=design, session=HEADLESS)


def released(step: Step) -> ScriptedDevice:
    """A participant who never touches the stick: every run lasts its time limit."""
    return ScriptedDevice()


class Answers:
    """The terminal: Enter at every "press Enter" prompt, the next answer at every questionnaire item."""

    def __init__(self, answers: list[str], interrupt_at: int | None = None) -> None:
        self.answers, self.interrupt_at, self.items = iter(answers), interrupt_at, 0
        self.said: list[str] = []

    def ask(self, prompt: str) -> str:
        if "Press Enter" in prompt:
            return ""
        if self.items == self.interrupt_at:
            raise KeyboardInterrupt
        answer = next(self.answers)
        self.items += answer.isdigit() and 1 <= int(answer) <= 7
        return answer

    def say(self, text: str) -> None:
        self.said.append(text)


def valid_answers() -> list[str]:
    return [str(1 + i % 7) for i in range(2 * N_ITEMS)]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A whole session of P02 (End-Effector first), with bad answers among the good ones."""
    study = tmp_path_factory.mktemp("study")
    good = valid_answers()
    term = Answers(["0", "8", "x", ""] + good[:1] + ["7.5"] + good[1:])
    outcome = run_participant(config(), study, ask=term.ask, say=term.say, device=released)
    return study, outcome, term, good


def test_a_whole_session_writes_what_the_analysis_reads(finished):
    study, outcome, term, good = finished
    assert outcome.finished and not outcome.stopped
    first, second = condition_order(1)
    assert first == "end-effector"
    assert outcome.ran == [f"practice {first}", f"trial 1 ({first} 1)", f"trial 2 ({first} 2)",
                           f"questionnaire {first}", f"practice {second}", f"trial 3 ({second} 1)",
                           f"trial 4 ({second} 2)", f"questionnaire {second}"]
    plan = schedule(DESIGN, 1)
    for t in plan:  # the counterbalanced order, each log tagged with its trial, the placement shared across conditions
        header, steps, end = read_log(simulate.trial_path(study, t))
        assert header["study"] == asdict(t.tag()) and end["reason"] == "duration" and len(steps) == 5
        assert header["seed"] == t.placement_seed and header["mapping"] == ("latent" if t.condition == "ours"
                                                                           else "end-effector")
    placements = {(t.condition, t.trial): read_log(simulate.trial_path(study, t))[0]["reset_options"]["placement"]
                  for t in plan}
    assert placements["ours", 1] == placements["end-effector", 1] != placements["ours", 2]
    for condition in (first, second):
        header, steps, end = read_log(practice_path(study, "P02", condition))
        assert header["study"] == {"participant": "P02", "condition": condition, "trial": 1, "practice": True}
        assert end["reason"] == "duration" and len(steps) == 3
    trials = analyze.trial_results(analyze.study_logs(study))  # practice left out
    assert [(t.participant, t.condition, t.trial) for t in trials] == [
        ("P02", "ours", 1), ("P02", "ours", 2), ("P02", "end-effector", 1), ("P02", "end-effector", 2)]
    assert not any(t.completed for t in trials) and all(t.total_time == pytest.approx(0.5) for t in trials)
    rows = analyze.read_likert(likert_path(study))
    items = questionnaire_items()
    assert len(rows) == 2 * N_ITEMS
    for n, row in enumerate(rows):  # fixed order, the first condition's answers first, the 2nd item reverse-scored
        scale, item, reversed_, _ = items[n % N_ITEMS]
        response = int(good[n])
        assert (row["condition"], row["scale"], row["item"]) == ([first, second][n // N_ITEMS], scale, str(item))
        assert row["score"] == (8 - response if reversed_ else response)
    assert sum("whole number from 1 to 7" in s for s in term.said) == 5  # 0, 8, x, "", 7.5 were asked again
    assert (study / "design.json").exists()


def test_a_finished_participant_and_other_settings_are_refused(finished, capsys):
    study = finished[0]
    with pytest.raises(ConfigError, match="P02 has finished the study"):
        run_participant(config(), study, ask=lambda _: "", say=lambda _: None, device=released)
    assert main(["study", "session", "--participant", "P02", "--out", str(study), "--trials", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ula: error: P02 has finished")
    with pytest.raises(ConfigError, match=r"other settings \(design differ"):
        run_participant(config("P03", StudyDesign(trials=1, practice_s=0.3, trial_s=0.5)), study,
                        ask=lambda _: "", say=lambda _: None, device=released)
    assert not (study / "logs" / "P03").exists()


@pytest.mark.parametrize("pid", ["X3", "P00", "p01", "P"])
def test_a_bad_participant_id_is_one_line(pid, tmp_path, capsys):
    assert main(["study", "session", "--participant", pid, "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ula: error:") and "P01, P02" in err[0]
    assert not (tmp_path / "s").exists()


def test_cli_refuses_a_folder_made_with_other_settings(tmp_path, capsys):
    check_design(StudySession(participant="P01", design=StudyDesign(trials=2)), tmp_path)
    assert main(["study", "session", "--participant", "P01", "--out", str(tmp_path), "--trials", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other settings (design differ from design.json)" in err[0]


class CtrlC(ScriptedDevice):
    """Ctrl-C pressed at the ``at``-th read of the device."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.reads = at, 0

    def read(self):
        self.reads += 1
        if self.reads == self.at:
            raise KeyboardInterrupt
        return super().read()


def test_an_interrupted_session_resumes_at_the_first_step_not_finished(tmp_path):
    cfg = config("P01")  # Ours first
    first, second = condition_order(0)
    t1, t2 = schedule(DESIGN, 0)[:2]
    term = Answers(valid_answers())
    out = run_participant(cfg, tmp_path, term.ask, term.say,
                          device=lambda step: CtrlC(7) if step.trial == t1 else ScriptedDevice())
    assert not out.finished and out.stopped == f"trial 1 ({first} 1)" and out.ran == [f"practice {first}"]
    practice = practice_path(tmp_path, "P01", first).read_bytes()
    out = run_participant(cfg, tmp_path, term.ask, term.say,
                          device=lambda step: CtrlC(7) if step.trial == t2 else ScriptedDevice())
    assert not out.finished and out.stopped == f"trial 2 ({first} 2)"
    assert out.ran == [f"trial 1 ({first} 1)"]  # practice done: not asked again
    assert practice_path(tmp_path, "P01", first).read_bytes() == practice
    t1_log = simulate.trial_path(tmp_path, schedule(DESIGN, 0)[0])
    kept = t1_log.read_bytes()
    aside = simulate.trial_path(tmp_path, t2).with_name("02-ours-2.jsonl.interrupted")
    assert read_log(aside)[2]["reason"] == "interrupted" and not simulate.trial_path(tmp_path, t2).exists()

    term = Answers(valid_answers(), interrupt_at=3)  # Ctrl-C at the questionnaire's 4th item
    out = run_participant(cfg, tmp_path, term.ask, term.say, device=released)
    assert not out.finished and out.stopped == f"questionnaire {first}"
    assert out.ran == [f"trial 2 ({first} 2)"]  # no practice again, trial 1 not redone
    assert len(analyze.read_likert(likert_path(tmp_path))) == 3

    term = Answers(valid_answers()[3:])
    out = run_participant(cfg, tmp_path, term.ask, term.say, device=released)
    assert out.finished and out.ran == [f"questionnaire {first}", f"practice {second}", f"trial 3 ({second} 1)",
                                        f"trial 4 ({second} 2)", f"questionnaire {second}"]
    assert t1_log.read_bytes() == kept
    rows = analyze.read_likert(likert_path(tmp_path))
    assert len(rows) == 2 * N_ITEMS and len({(r["condition"], r["scale"], r["item"]) for r in rows}) == 2 * N_ITEMS
    assert len(analyze.trial_results(analyze.study_logs(tmp_path))) == 4


def test_a_trial_ends_completed_at_its_goals_and_quit_ends_practice(tmp_path, monkeypatch):
    # A goal at the start state: the goal check (the simulated study's) ends the trial at its first decision.
    monkeypatch.setitem(simulate.TRIAL_TASKS, "opening", simulate.TrialTask(start={"opening": 0.0}, goals=((0.0,),)))
    design = StudyDesign(trials=1, practice_s=60.0, trial_s=60.0)
    answers = itertools.cycle("4")
    out = run_participant(config("P01", design), tmp_path, ask=lambda p: "" if "Enter" in p else next(answers),
                          say=lambda _: None,
                          device=lambda step: ScriptedDevice(actions=[[Action.QUIT]]) if step.kind == "practice"
                          else ScriptedDevice())
    assert out.finished
    for condition in condition_order(0):
        _, steps, end = read_log(practice_path(tmp_path, "P01", condition))
        assert end["reason"] == "quit" and not steps
    trials = analyze.trial_results(analyze.study_logs(tmp_path))
    assert len(trials) == 2 and all(t.completed for t in trials)


def test_cli_session_with_a_gamepad_in_real_time(tmp_path, monkeypatch, capsys):
    from ula.teleop.virtual_joystick import VirtualGamepad

    per_condition = ["", ""] + ["5"] * N_ITEMS  # Enter before practice and the trial, then the questionnaire
    monkeypatch.setattr("sys.stdin", io.StringIO("\n".join(2 * per_condition) + "\n"))
    pad = VirtualGamepad()
    try:
        rc = main(["study", "session", "--participant", "P01", "--out", str(tmp_path), "--device", "gamepad",
                   "--viewer", "none", "--trials", "1", "--practice-s", "0.2", "--trial-s", "0.3"])
    finally:
        pad.unplug()
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert f"ula study analyze {tmp_path} --likert {tmp_path / 'likert.csv'}" in out
    trials = analyze.trial_results(analyze.study_logs(tmp_path))
    assert [t.condition for t in trials] == ["ours", "end-effector"]
    assert all(t.total_time == pytest.approx(0.3, abs=0.05) for t in trials)
    assert read_log(trials[0].log)[0]["device"] != "scripted"
    assert len(analyze.read_likert(likert_path(tmp_path))) == 2 * N_ITEMS
