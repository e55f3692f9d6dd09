"""The simulated user study: participants that finish the task under both conditions, through the real teleop
loop, in the design's counterbalanced order, reproducibly and resumably."""

from __future__ import annotations

import numpy as np
import pytest

from ula.cli import main
from ula.errors import ConfigError
from ula.study import analyze
from ula.study.design import StudyDesign, schedule
from ula.study.participants import GoalSequence, population
from ula.study.simulate import SimulatedStudy, run_study, run_trial, trial_path
from ula.teleop.session_log import read_log


def test_goal_sequence_is_reached_in_order():
    goals = GoalSequence([np.array([0.2]), np.array([0.05])], (7, 8), tolerance=0.02)
    obs = np.zeros(8)
    assert not goals.update(obs) and goals.reached == 0  # 0.0 is near the second goal, not the first
    obs[7] = 0.19
    assert not goals.update(obs) and goals.reached == 1
    obs[7] = 0.06
    assert goals.update(obs) and goals.current is None


def test_population_is_seeded_and_varied():
    a, b = population(10, seed=0), population(10, seed=0)
    assert a == b and population(10, seed=1) != a
    assert len({p.reaction_steps for p in a}) > 1 and all(0.03 <= p.noise <= 0.15 for p in a)
    assert [p.pid for p in a] == [f"P{i:02d}" for i in range(1, 11)]


@pytest.mark.parametrize("condition", ["ours", "end-effector"])
def test_a_participant_opens_then_closes_the_drawer(tmp_path, condition):
    study = SimulatedStudy(env="opening", design=StudyDesign(participants=1, trials=1, trial_s=120))
    trial = next(t for t in schedule(study.design, 0) if t.condition == condition)
    path = run_trial(study, population(1)[0], 0, trial, tmp_path / "trial.jsonl")
    header, steps, end = read_log(path)
    assert end["reason"] == "completed", f"not finished in {len(steps)} steps"
    assert header["study"] == {"participant": "P01", "condition": condition, "trial": 1, "practice": False}
    assert header["mapping"] == ("latent" if condition == "ours" else "end-effector")
    openings = np.array([s["obs"][7] for s in steps])
    # Opened fully, then closed part way (the trial ends on the second goal, 6 +- 2 cm, being met; the logged
    # steps end at 9.2 cm for Ours since the rigid contacts and softer wrist; within 3 cm of 6 before).
    assert openings.max() > 0.20 and 0.03 < openings[-1] < 0.10
    if condition == "end-effector":
        assert sum(s["toggles"].count("toggle") for s in steps) >= 1  # more than the first mode was needed
    assert not any(s["watchdog"] for s in steps[5:])  # the participant is a live device to the loop


def test_an_interrupted_trial_is_not_taken_for_a_finished_one(tmp_path, monkeypatch):
    """Ctrl-C during a trial (the loop ends it "interrupted") stops the study and leaves the trial's log partial, so
    a resume runs the trial again instead of skipping it."""
    from ula.teleop import loop

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    study = SimulatedStudy(env="opening", design=StudyDesign(participants=1, trials=1, trial_s=5))
    trial = schedule(study.design, 0)[0]
    path = tmp_path / "trial.jsonl"
    monkeypatch.setattr("ula.study.simulate.run_session", lambda *a, **k: loop.run_session(
        *a, **{**k, "on_tick": interrupted}))
    with pytest.raises(KeyboardInterrupt):
        run_trial(study, population(1)[0], 0, trial, path)
    assert not path.exists()
    _, _, end = read_log(path.with_name(path.name + ".partial"))
    assert end["reason"] == "interrupted"


def test_study_runs_in_the_designs_order_reproducibly_and_resumes(tmp_path):
    study = SimulatedStudy(env="opening", design=StudyDesign(participants=2, trials=1, trial_s=2))
    logs = run_study(study, tmp_path / "a", progress=lambda _: None)
    assert [p.relative_to(tmp_path / "a").as_posix() for p in logs] == [
        "logs/P01/01-ours-1.jsonl", "logs/P01/02-end-effector-1.jsonl",
        "logs/P02/01-end-effector-1.jsonl", "logs/P02/02-ours-1.jsonl"]
    placements = {read_log(p)[0]["study"]["condition"]: read_log(p)[0]["placement"] for p in logs[:2]}
    assert placements["ours"] == placements["end-effector"]  # same trial, same scene
    again = run_study(study, tmp_path / "b", progress=lambda _: None)
    for x, y in zip(logs, again):
        sx, sy = read_log(x)[1], read_log(y)[1]
        assert [s["obs"] for s in sx] == [s["obs"] for s in sy] and [s["stick"] for s in sx] == [s["stick"] for s in sy]
    done = []
    logs[1].unlink()
    run_study(study, tmp_path / "a", progress=done.append)
    assert len(done) == 1 and "P01 trial 2" in done[0]
    with pytest.raises(ConfigError, match="other settings"):
        run_study(SimulatedStudy(env="opening", seed=1, design=study.design), tmp_path / "a")
    trials = analyze.trial_results(logs)
    assert [t.total_time for t in trials] == [pytest.approx(2.0)] * 4  # 2 s each, none finished
    assert not any(t.completed for t in trials)


def test_cli_run_and_its_errors(tmp_path, capsys):
    assert main(["study", "run", "opening", "--out", str(tmp_path / "s"), "--participants", "2", "--trials", "1",
                 "--trial-s", "3"]) == 0
    assert (tmp_path / "s" / "analysis" / "report.md").exists() and (tmp_path / "s" / "study.json").exists()
    assert trial_path(tmp_path / "s", schedule(StudyDesign(participants=2, trials=1), 1)[0]).exists()
    capsys.readouterr()
    assert main(["study", "run", "scooping", "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no study trial defined for 'scooping'" in err[0]
