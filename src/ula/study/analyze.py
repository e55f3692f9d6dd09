"""Analysis of a user study, real or simulated: per-trial measures, the within-subject tests, the questionnaire.

Input: the session logs of the study's trials (``ula teleop`` logs whose header carries a ``study`` entry:
participant, condition, trial, practice; practice runs are left out) and, optionally, the questionnaire's answers
(CSV, long format, one row per answer: ``participant,condition,scale,item,reversed,response``).

Per trial: Total Time, Control Time, Consistency and mode switches (:mod:`ula.teleop.metrics`), and whether the
task was completed (the log's end reason is ``completed``). A trial that was not completed keeps the time it ran.
From the env's ``info`` at the last logged step: in a task of subtasks (Household), how many were done in order
(all, where the trial was completed), and how many objects were off the table.

**Tests.** Each measure is averaged over a participant's trials per condition, and the conditions are compared
with a one-way repeated-measures ANOVA (pingouin ``rm_anova``; with two conditions F(1, n-1) equals the paired
t-test's t squared). Participants who lack a condition are left out and listed. The same test with each
(participant, trial) pair as a unit is reported beside it: its F(1, n x trials - 1) is what the paper's F(1,19)
for 10 participants x 2 trials suggests it ran.

**Questionnaire.** Reverse-scored items are recoded (8 - answer on a 7-point scale). Per scale: Cronbach's alpha
over its items (all participant x condition answers; pingouin ``cronbach_alpha``), the scale score (mean of its
items), and the conditions compared with the repeated-measures ANOVA and a Wilcoxon signed-rank test (answers are
ordinal). The combined score is the mean of the scales, as the paper grouped them.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ula.errors import ArtifactError, ConfigError, MissingExtraError
from ula.study.design import CONDITIONS, LIKERT_POINTS
from ula.teleop.metrics import require_a_session, session_metrics
from ula.teleop.session_log import read_log

MEASURES = {
    "total_time": ("Total Time", "s", "lower"),
    "control_time": ("Control Time", "s", "lower"),
    "consistency": ("Consistency", "", "higher"),
    "mode_switches": ("Mode switches", "", "lower"),
}
"""Measure -> (name, unit, which direction is better)."""

LIKERT_COLUMNS = ("participant", "condition", "scale", "item", "reversed", "response")


STUDY_EXTRA = ("pingouin", "pandas")
"""The modules of the optional extra ``study`` the analysis imports (pingouin brings pandas)."""


def require_study_extra() -> None:
    """Refuse, before any work, a command whose analysis would fail at its end for want of the ``study`` extra
    (``ula study run`` would run every trial first)."""
    for module in STUDY_EXTRA:
        _require(module)


def _require(module: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(f'the study analysis needs the optional extra: pip install -e ".[study]" ({module} '
                                "is not installed)") from exc


def _pingouin() -> Any:
    return _require("pingouin")


@dataclass(frozen=True)
class TrialResult:
    """The measures of one trial (see the module docstring)."""

    participant: str
    condition: str
    trial: int
    total_time: float
    control_time: float
    consistency: float
    mode_switches: int
    completed: bool
    log: str
    subtasks: int | None = None
    """Subtasks done in order by the end (None: the task has none, or the log does not say)."""
    off_table: int | None = None
    """Objects off the table at the end (None: the log does not say)."""


@dataclass(frozen=True)
class Comparison:
    """One repeated-measures comparison of the two conditions.

    Attributes:
        measure: the measure or scale compared.
        units: "participants" (means over trials) or "trials" (each participant x trial a unit).
        n: units in the test.
        means: condition -> mean over units.
        sds: condition -> standard deviation over units.
        medians: condition -> median over units.
        f: the ANOVA's F.
        df: (effect, error) degrees of freedom.
        p: its p-value.
        ng2: generalised eta squared.
        wilcoxon_p: Wilcoxon signed-rank p-value (questionnaire scales only).
    """

    measure: str
    units: str
    n: int
    means: dict[str, float]
    sds: dict[str, float]
    medians: dict[str, float]
    f: float
    df: tuple[int, int]
    p: float
    ng2: float
    wilcoxon_p: float | None = None


@dataclass(frozen=True)
class ScaleReliability:
    """Cronbach's alpha of one questionnaire scale (NaN with fewer than two items)."""

    scale: str
    items: int
    alpha: float
    ci: tuple[float, float]


@dataclass
class StudyAnalysis:
    """Everything :func:`analyze` finds; ``to_dict`` is what ``analysis.json`` holds."""

    trials: list[TrialResult]
    excluded: list[str]
    comparisons: list[Comparison]
    reliability: list[ScaleReliability] = field(default_factory=list)
    scales: list[Comparison] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"trials": [asdict(t) for t in self.trials], "excluded": self.excluded,
                "comparisons": [asdict(c) for c in self.comparisons],
                "reliability": [asdict(r) for r in self.reliability], "scales": [asdict(s) for s in self.scales]}

    def comparison(self, measure: str, units: str = "participants") -> Comparison:
        """The comparison of ``measure`` (a measure of :data:`MEASURES` or a questionnaire scale)."""
        for c in [*self.comparisons, *self.scales]:
            if c.measure == measure and c.units == units:
                return c
        raise KeyError(f"{measure} ({units})")


def study_logs(folder: Path) -> list[Path]:
    """Every session log (``*.jsonl``) under ``folder``, sorted."""
    folder = Path(folder)
    if folder.is_file():
        raise ArtifactError(f"study folder {folder} is a file; name the folder that holds the study's logs")
    if not folder.is_dir():
        raise ArtifactError(f"study folder {folder} does not exist")
    return sorted(folder.rglob("*.jsonl"))


def trial_results(paths: Sequence[Path]) -> list[TrialResult]:
    """The measures of every study trial among ``paths`` (logs without a study entry and practice are skipped)."""
    out = []
    seen: dict[tuple[str, str, int], str] = {}
    for path in paths:
        header, steps, end = read_log(Path(path))
        tag = header.get("study")
        if not isinstance(tag, dict) or tag.get("practice"):
            continue
        try:
            pid, condition, trial = str(tag["participant"]), str(tag["condition"]), int(tag["trial"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"{path}: its study entry needs participant, condition and trial") from exc
        if condition not in CONDITIONS:
            raise ArtifactError(f"{path}: unknown condition '{condition}'; conditions: {', '.join(CONDITIONS)}")
        key = (pid, condition, trial)
        if key in seen:
            raise ArtifactError(f"{path} and {seen[key]} are both trial {trial} of {pid} under {condition}")
        seen[key] = str(path)
        require_a_session(path, steps, end)
        m = session_metrics(header, steps, str(path))
        completed = end is not None and end.get("reason") == "completed"
        info = (steps[-1].get("info") or {}) if steps else {}
        out.append(TrialResult(pid, condition, trial, m.total_time, m.control_time, m.consistency, m.mode_switches,
                               completed=completed, log=str(path), subtasks=_subtasks_done(info, completed),
                               off_table=info.get("off_table")))
    return sorted(out, key=lambda t: (t.participant, CONDITIONS.index(t.condition), t.trial))


def _subtasks_done(info: dict[str, Any], completed: bool) -> int | None:
    """How many of the env's subtasks (``info["subtasks"]``, in order) were done: all of them in a completed trial
    (its last logged step comes before the state that completed it)."""
    done = info.get("subtasks")
    if not isinstance(done, dict):
        return None
    if completed:
        return len(done)
    return next((i for i, v in enumerate(done.values()) if not v), len(done))


def _rm_anova(rows: list[dict[str, Any]], dv: str, subject: str) -> tuple[float, tuple[int, int], float, float]:
    import pandas as pd

    pg = _pingouin()
    table = pg.rm_anova(data=pd.DataFrame(rows), dv=dv, within="condition", subject=subject, detailed=False)
    r = table.iloc[0]
    return float(r["F"]), (int(r["ddof1"]), int(r["ddof2"])), float(r["p_unc"]), float(r["ng2"])


def _compare(measure: str, units: str, values: dict[str, dict[str, float]], wilcoxon: bool = False) -> Comparison:
    """Compare the conditions over units that have a finite value under both (``values[unit][condition]``)."""
    paired = {u: v for u, v in values.items()
              if all(c in v and math.isfinite(v[c]) for c in CONDITIONS)}
    a = np.array([paired[u][CONDITIONS[0]] for u in paired])
    b = np.array([paired[u][CONDITIONS[1]] for u in paired])
    means = {CONDITIONS[0]: float(np.mean(a)) if len(a) else math.nan,
             CONDITIONS[1]: float(np.mean(b)) if len(b) else math.nan}
    sds = {CONDITIONS[0]: float(np.std(a, ddof=1)) if len(a) > 1 else math.nan,
           CONDITIONS[1]: float(np.std(b, ddof=1)) if len(b) > 1 else math.nan}
    medians = {CONDITIONS[0]: float(np.median(a)) if len(a) else math.nan,
               CONDITIONS[1]: float(np.median(b)) if len(b) else math.nan}
    f, df, p, ng2, wp = math.nan, (1, max(len(a) - 1, 0)), math.nan, math.nan, None
    if len(a) >= 2 and np.any(a != b):
        rows = [{"unit": u, "condition": c, "y": v[c]} for u, v in paired.items() for c in CONDITIONS]
        f, df, p, ng2 = _rm_anova(rows, "y", "unit")
        if wilcoxon:
            wp = float(_pingouin().wilcoxon(a, b).iloc[0]["p_val"])
    return Comparison(measure, units, len(a), means, sds, medians, f, df, p, ng2, wp)


REVERSED = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}
"""What the ``reversed`` column may hold (any case): ``ula study session`` writes 1 and 0."""


def read_likert(path: Path) -> list[dict[str, Any]]:
    """The questionnaire's answers from a CSV (:data:`LIKERT_COLUMNS`), reverse-scored items recoded.

    Every row is checked, and a bad one is refused with its line: a short or long row (fields would shift), an
    empty participant, condition, scale or item, a response that is not a whole number 1..7, a ``reversed`` not in
    :data:`REVERSED`, an unknown condition, a second answer to the same item. A UTF-8 byte-order mark (spreadsheet
    programs write one) is skipped.

    Raises:
        ArtifactError: the file does not exist or is not UTF-8 text.
        ConfigError: a column is missing, or a row is bad (see above).
    """
    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"questionnaire file {path} does not exist")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise ArtifactError(f"{path}:{line}: not UTF-8 text ({exc.reason}); save the questionnaire as UTF-8 "
                            "CSV") from None
    reader = csv.DictReader(io.StringIO(text, newline=""), strict=True)  # a stray quote is an error
    try:
        fields = reader.fieldnames or []
        if not fields:
            raise ConfigError(f"{path} is empty; the questionnaire CSV needs a header {','.join(LIKERT_COLUMNS)} "
                              "and a row per answer")
        missing = [c for c in LIKERT_COLUMNS if c not in fields]
        if missing:
            raise ConfigError(f"{path}: missing column(s) {', '.join(missing)}; the questionnaire CSV needs "
                              f"{','.join(LIKERT_COLUMNS)}")
        rows: list[dict[str, Any]] = []
        seen: dict[tuple[str, str, str, str], int] = {}
        for rec in reader:
            rows.append(_likert_row(rec, path, reader.line_num, len(fields), seen))
    except csv.Error as exc:
        raise ConfigError(f"{path}:{reader.line_num + 1}: not readable as CSV ({exc})") from None
    if not rows:
        raise ConfigError(f"{path} holds no answers")
    return rows


def _likert_row(rec: dict[str | None, Any], path: Path, line: int, n_fields: int,
                seen: dict[tuple[str, str, str, str], int]) -> dict[str, Any]:
    """One checked answer of :func:`read_likert`, the row ending on ``line`` (``seen``: the line of each answer
    so far, updated)."""
    where = f"{path}:{line}"
    if None in rec or None in rec.values():  # csv.DictReader's marks of a long row, and of a short one
        given = n_fields + len(rec.get(None) or []) - sum(v is None for v in rec.values())
        raise ConfigError(f"{where}: {given} fields where the header has {n_fields}; each row needs "
                          f"{','.join(LIKERT_COLUMNS)}")
    for column in ("participant", "condition", "scale", "item"):
        if not rec[column].strip():
            raise ConfigError(f"{where}: the {column} is empty")
    try:
        response = int(rec["response"])
    except ValueError:
        raise ConfigError(f"{where}: response must be a whole number 1..{LIKERT_POINTS}, got "
                          f"{rec['response']!r}") from None
    if not 1 <= response <= LIKERT_POINTS:
        raise ConfigError(f"{where}: response {response} is outside 1..{LIKERT_POINTS}")
    reversed_ = REVERSED.get(rec["reversed"].strip().lower())
    if reversed_ is None:
        raise ConfigError(f"{where}: reversed must be 1 or 0 (true/false, yes/no), got {rec['reversed']!r}")
    if rec["condition"] not in CONDITIONS:
        raise ConfigError(f"{where}: unknown condition '{rec['condition']}'; conditions: {', '.join(CONDITIONS)}")
    key = (rec["participant"], rec["condition"], rec["scale"], rec["item"])
    if key in seen:
        raise ConfigError(f"{where}: a second answer of {key[0]} to {key[2]} item {key[3]} under {key[1]} (the first "
                          f"is on line {seen[key]}); keep one")
    seen[key] = line
    score = LIKERT_POINTS + 1 - response if reversed_ else response
    return {"participant": rec["participant"], "condition": rec["condition"], "scale": rec["scale"],
            "item": rec["item"], "score": float(score)}


def _questionnaire(rows: list[dict[str, Any]]) -> tuple[list[ScaleReliability], list[Comparison]]:
    import pandas as pd

    pg = _pingouin()
    df = pd.DataFrame(rows)
    reliability, comparisons = [], []
    scores: dict[str, dict[str, dict[str, float]]] = {}
    for scale in dict.fromkeys(df["scale"]):
        part = df[df["scale"] == scale]
        wide = part.pivot_table(index=["participant", "condition"], columns="item", values="score")
        if wide.shape[1] >= 2:
            alpha, ci = pg.cronbach_alpha(data=wide)
            reliability.append(ScaleReliability(scale, wide.shape[1], float(alpha), (float(ci[0]), float(ci[1]))))
        else:
            reliability.append(ScaleReliability(scale, wide.shape[1], math.nan, (math.nan, math.nan)))
        per = part.groupby(["participant", "condition"])["score"].mean()
        scores[scale] = {}
        for (pid, condition), v in per.items():
            scores[scale].setdefault(pid, {})[condition] = float(v)
        comparisons.append(_compare(scale, "participants", scores[scale], wilcoxon=True))
    combined: dict[str, dict[str, float]] = {}
    for pid in {p for s in scores.values() for p in s}:
        for condition in CONDITIONS:
            vals = [s[pid][condition] for s in scores.values() if condition in s.get(pid, {})]
            if len(vals) == len(scores):
                combined.setdefault(pid, {})[condition] = float(np.mean(vals))
    comparisons.append(_compare("combined", "participants", combined, wilcoxon=True))
    return reliability, comparisons


def analyze(trials: Sequence[TrialResult], likert: list[dict[str, Any]] | None = None) -> StudyAnalysis:
    """The within-subject comparison of every measure, and of the questionnaire's scales when given."""
    if not trials:
        raise ArtifactError("no study trials found: the logs need a study entry (made by `ula study session` or "
                            "`ula study run`)")
    conditions: dict[str, set[str]] = {}
    for t in trials:
        conditions.setdefault(t.participant, set()).add(t.condition)
    excluded = sorted(p for p, c in conditions.items() if len(c) < len(CONDITIONS))
    kept = [t for t in trials if t.participant not in excluded]
    comparisons = []
    for measure in MEASURES:
        by_participant: dict[str, dict[str, list[float]]] = {}
        by_trial: dict[str, dict[str, float]] = {}
        for t in kept:
            value = float(getattr(t, measure))
            by_participant.setdefault(t.participant, {}).setdefault(t.condition, []).append(value)
            by_trial.setdefault(f"{t.participant}/{t.trial}", {})[t.condition] = value
        means = {p: {c: float(np.mean([x for x in v if math.isfinite(x)])) if any(map(math.isfinite, v))
                     else math.nan for c, v in per.items()} for p, per in by_participant.items()}
        comparisons.append(_compare(measure, "participants", means))
        comparisons.append(_compare(measure, "trials", by_trial))
    analysis = StudyAnalysis(list(trials), excluded, comparisons)
    if likert is not None:
        analysis.reliability, analysis.scales = _questionnaire(likert)
    return analysis
