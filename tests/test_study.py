"""The user study's design and analysis, checked against statistics computed independently (scipy, statsmodels,
and formulas by hand)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from ula.cli import main
from ula.errors import ArtifactError, ConfigError
from ula.study import analyze as study
from ula.study.design import CONDITIONS, QUESTIONNAIRE, StudyDesign, condition_order, schedule
from ula.study.report import write_report
from ula.teleop.session_log import SessionLog

HZ = 10.0


def write_trial(path, pid, condition, trial, steps, pressed, turns, switches=0, completed=True, practice=False):
    """A session log of ``steps`` control steps: the stick held right for ``pressed`` of them (the rest released),
    reversing direction ``turns`` times among the pressed ones; ``switches`` toggle presses."""
    header = {"env_id": "ula/Opening-v0", "mapping": "latent", "control_hz": HZ, "deadband": 0.1,
              "study": {"participant": pid, "condition": condition, "trial": trial, "practice": practice}}
    log = SessionLog(path, header)
    flips = set(np.linspace(1, pressed - 1, turns, dtype=int).tolist()) if turns else set()
    sign = 1.0
    for k in range(steps):
        if k in flips:
            sign = -sign
        stick = [sign * 0.8, 0.0] if k < pressed else [0.0, 0.0]
        log.step(k=k, t=k / HZ, stick=stick, u=stick, toggles=["toggle"] if k < switches else [])
    log.end("completed" if completed else "quit", steps / HZ)
    return path


def make_study(folder, n=6, seed=0):
    """A small study whose true measures are known; Ours is faster for most participants."""
    rng = np.random.default_rng(seed)
    truth = {}
    for i in range(n):
        pid = f"P{i + 1:02d}"
        for condition in CONDITIONS:
            for trial in (1, 2):
                steps = int(rng.integers(150, 400)) - (60 if condition == "ours" else 0)
                pressed = int(steps * rng.uniform(0.4, 0.9))
                turns = int(rng.integers(0, 20))
                write_trial(folder / pid / f"{condition}-{trial}.jsonl", pid, condition, trial, steps, pressed, turns,
                            switches=int(rng.integers(0, 6)))
                truth[pid, condition, trial] = (steps / HZ, pressed / HZ)
    return truth


def test_design_is_counterbalanced_with_the_same_placements_under_both_conditions():
    design = StudyDesign(participants=10, trials=2)
    firsts = [schedule(design, i)[0].condition for i in range(design.participants)]
    assert firsts.count("ours") == firsts.count("end-effector") == 5
    for i in range(design.participants):
        trials = schedule(design, i)
        assert [t.order for t in trials] == [1, 2, 3, 4]
        assert [t.condition for t in trials] == [condition_order(i)[0]] * 2 + [condition_order(i)[1]] * 2
        seeds = {(t.condition, t.trial): t.placement_seed for t in trials}
        assert seeds["ours", 1] == seeds["end-effector", 1] != seeds["ours", 2] == seeds["end-effector", 2]


def test_trial_measures_from_the_logs(tmp_path):
    truth = make_study(tmp_path, n=3)
    write_trial(tmp_path / "P01" / "practice.jsonl", "P01", "ours", 1, 50, 10, 0, practice=True)
    trials = study.trial_results(study.study_logs(tmp_path))
    assert len(trials) == 12  # practice left out
    for t in trials:
        total, control = truth[t.participant, t.condition, t.trial]
        assert t.total_time == pytest.approx(total) and t.control_time == pytest.approx(control)
        assert t.completed and -1.0 <= t.consistency <= 1.0


def test_within_subject_test_equals_the_paired_t_test_and_statsmodels(tmp_path):
    import pandas as pd
    from scipy import stats
    from statsmodels.stats.anova import AnovaRM

    make_study(tmp_path, n=6)
    analysis = study.analyze(study.trial_results(study.study_logs(tmp_path)))
    for measure in ("total_time", "control_time", "consistency"):
        rows = [(t.participant, t.condition, getattr(t, measure)) for t in analysis.trials]
        df = pd.DataFrame(rows, columns=["p", "c", "y"]).groupby(["p", "c"], as_index=False)["y"].mean()
        ours = df[df.c == "ours"].sort_values("p").y.to_numpy()
        ee = df[df.c == "end-effector"].sort_values("p").y.to_numpy()
        t_stat, p_t = stats.ttest_rel(ours, ee)
        sm = AnovaRM(df, depvar="y", subject="p", within=["c"]).fit().anova_table.iloc[0]
        c = analysis.comparison(measure)
        assert c.n == 6 and c.df == (1, 5)
        assert c.f == pytest.approx(t_stat**2, rel=1e-9) == pytest.approx(sm["F Value"], rel=1e-9)
        assert c.p == pytest.approx(p_t, rel=1e-9) == pytest.approx(sm["Pr > F"], rel=1e-9)
        assert c.means["ours"] == pytest.approx(ours.mean()) and c.sds["ours"] == pytest.approx(ours.std(ddof=1))
        per_trial = analysis.comparison(measure, "trials")
        assert per_trial.n == 12 and per_trial.df == (1, 11)
    assert analysis.comparison("total_time").means["ours"] < analysis.comparison("total_time").means["end-effector"]


def test_a_participant_without_both_conditions_is_left_out(tmp_path):
    make_study(tmp_path, n=3)
    write_trial(tmp_path / "P09" / "ours-1.jsonl", "P09", "ours", 1, 100, 50, 0)
    analysis = study.analyze(study.trial_results(study.study_logs(tmp_path)))
    assert analysis.excluded == ["P09"] and analysis.comparison("total_time").n == 3


def test_a_trial_logged_twice_is_an_error(tmp_path):
    write_trial(tmp_path / "a.jsonl", "P01", "ours", 1, 20, 10, 0)
    write_trial(tmp_path / "b.jsonl", "P01", "ours", 1, 20, 10, 0)
    with pytest.raises(ArtifactError, match="both trial 1 of P01"):
        study.trial_results(study.study_logs(tmp_path))


def write_likert(path, n=8, seed=0):
    """Answers of ``n`` participants who like Ours a little more; the second item of each scale reversed."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        for condition in CONDITIONS:
            for scale in QUESTIONNAIRE:
                attitude = rng.normal(4.5 if condition == "ours" else 4.0, 1.0)
                for item in (1, 2):
                    agree = int(np.clip(round(attitude + rng.normal(0, 0.7)), 1, 7))
                    rows.append({"participant": f"P{i + 1:02d}", "condition": condition, "scale": scale,
                                 "item": item, "reversed": int(item == 2),
                                 "response": agree if item == 1 else 8 - agree})
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=study.LIKERT_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    return rows


def test_questionnaire_reliability_and_scales_by_hand(tmp_path):
    from scipy import stats

    raw = write_likert(tmp_path / "likert.csv")
    analysis = study.analyze([study.TrialResult("P01", c, 1, 1.0, 1.0, 1.0, 0, True, "") for c in CONDITIONS],
                             study.read_likert(tmp_path / "likert.csv"))
    assert {r.scale for r in analysis.reliability} == set(QUESTIONNAIRE)
    for scale in QUESTIONNAIRE:
        score = {(r["participant"], r["condition"], r["item"]): (8 - r["response"] if r["reversed"] else r["response"])
                 for r in raw if r["scale"] == scale}
        units = sorted({(p, c) for p, c, _ in score})
        items = np.array([[score[p, c, k] for k in (1, 2)] for p, c in units], dtype=float)
        k = items.shape[1]
        alpha = k / (k - 1) * (1 - items.var(axis=0, ddof=1).sum() / items.sum(axis=1).var(ddof=1))
        rel = next(r for r in analysis.reliability if r.scale == scale)
        assert rel.alpha == pytest.approx(alpha, rel=1e-9) and rel.items == 2
        mean = {u: items[j].mean() for j, u in enumerate(units)}
        pids = sorted({p for p, _ in units})
        a = np.array([mean[p, "ours"] for p in pids])
        b = np.array([mean[p, "end-effector"] for p in pids])
        c = analysis.comparison(scale)
        assert c.means["ours"] == pytest.approx(a.mean())
        assert c.f == pytest.approx(stats.ttest_rel(a, b).statistic ** 2, rel=1e-9)
        assert c.wilcoxon_p == pytest.approx(stats.wilcoxon(a, b).pvalue, rel=1e-6)
    assert analysis.comparison("combined").n == 8


@pytest.mark.parametrize(("column", "value", "message"), [
    ("response", "8", "outside 1..7"), ("response", "x", "whole number"), ("condition", "joystick", "unknown condition")])
def test_bad_questionnaire_answers_are_named(tmp_path, column, value, message):
    rows = write_likert(tmp_path / "likert.csv", n=2)
    rows[3][column] = value
    with open(tmp_path / "likert.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=study.LIKERT_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    with pytest.raises(ConfigError, match=rf"likert.csv:5: .*{message}"):
        study.read_likert(tmp_path / "likert.csv")


def test_report_and_cli(tmp_path, capsys):
    make_study(tmp_path / "logs", n=4)
    write_likert(tmp_path / "likert.csv", n=4)
    assert main(["study", "analyze", str(tmp_path / "logs"), "--likert", str(tmp_path / "likert.csv"),
                 "--out", str(tmp_path / "report")]) == 0
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| Total Time | 4 |" in report and "Cronbach" in report and "| combined | 4 |" in report
    for measure in study.MEASURES:
        assert (tmp_path / "report" / f"{measure}.png").stat().st_size > 1000
    with open(tmp_path / "report" / "trials.csv") as f:
        assert len(list(csv.DictReader(f))) == 16
    capsys.readouterr()
    assert main(["study", "analyze", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ula: error:") and "does not exist" in err[0]


def test_report_writes_without_the_questionnaire(tmp_path):
    make_study(tmp_path / "logs", n=2)
    analysis = study.analyze(study.trial_results(study.study_logs(tmp_path / "logs")))
    text = write_report(analysis, tmp_path / "out").read_text()
    assert "Questionnaire" not in text and math.isfinite(analysis.comparison("total_time").f)
