"""The study report: ``report.md``, ``analysis.json``, ``trials.csv`` and one figure per measure."""

from __future__ import annotations

import csv
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ula.files import atomic_path, write_json_atomic, write_text_atomic
from ula.study.analyze import MEASURES, Comparison, StudyAnalysis
from ula.study.design import CONDITIONS

LABELS = {"ours": "Ours", "end-effector": "End-Effector"}


def _num(x: float, digits: int = 2) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _p(p: float | None) -> str:
    if p is None or not math.isfinite(p):
        return "-"
    return "< .001" if p < 0.001 else f"{p:.3f}"


def _row(c: Comparison, name: str, unit: str = "") -> str:
    a, b = CONDITIONS
    u = f" {unit}" if unit else ""
    wil = f" | {_p(c.wilcoxon_p)}" if c.wilcoxon_p is not None else ""
    return (f"| {name} | {c.n} | {_num(c.means[a])} ± {_num(c.sds[a])}{u} ({_num(c.medians[a])}) "
            f"| {_num(c.means[b])} ± {_num(c.sds[b])}{u} ({_num(c.medians[b])}) "
            f"| F({c.df[0]},{c.df[1]}) = {_num(c.f)} | {_p(c.p)} | {_num(c.ng2, 3)}{wil} |")


def figure(analysis: StudyAnalysis, measure: str, path: Path) -> Path:
    """One measure: each participant's mean per condition (grey lines) and the condition means ± SE."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name, unit, better = MEASURES[measure]
    per: dict[str, dict[str, list[float]]] = {}
    for t in analysis.trials:
        if t.participant not in analysis.excluded and math.isfinite(float(getattr(t, measure))):
            per.setdefault(t.participant, {}).setdefault(t.condition, []).append(float(getattr(t, measure)))
    fig, ax = plt.subplots(figsize=(3.6, 3.2))
    xs = np.arange(len(CONDITIONS))
    for values in per.values():
        if all(c in values for c in CONDITIONS):
            ax.plot(xs, [np.mean(values[c]) for c in CONDITIONS], color="0.75", lw=1, marker="o", ms=3)
    c = analysis.comparison(measure)
    se = [c.sds[k] / math.sqrt(c.n) if c.n > 1 else 0.0 for k in CONDITIONS]
    ax.bar(xs, [c.means[k] for k in CONDITIONS], yerr=se, width=0.5, color=["tab:blue", "tab:orange"], alpha=0.6,
           capsize=4)
    ax.set_xticks(xs, [LABELS[k] for k in CONDITIONS])
    ax.set_ylabel(f"{name} ({unit})" if unit else name)
    ax.set_title(f"{name}: p = {_p(c.p)} ({better} is better)", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return path


def write_report(analysis: StudyAnalysis, out: Path, title: str = "User study") -> Path:
    """Write the report files into ``out``; returns the path of ``report.md``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "analysis.json", analysis.to_dict())
    with atomic_path(out / "trials.csv") as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(asdict(analysis.trials[0])))
        writer.writeheader()
        writer.writerows(asdict(t) for t in analysis.trials)
    participants = sorted({t.participant for t in analysis.trials} - set(analysis.excluded))
    done = sum(t.completed for t in analysis.trials)
    lines = [f"# {title}", "",
             f"{len(participants)} participants, {len(analysis.trials)} trials ({done} completed)."
             + (f" Left out (a condition missing): {', '.join(analysis.excluded)}." if analysis.excluded else ""),
             "", "## Measures", "",
             ("Mean ± SD (median) over participants (each participant's mean over their trials); one-way "
              "repeated-measures ANOVA (pingouin). Rows \"per trial\" take each participant x trial pair as a "
              "unit."), "",
             f"| measure | n | {LABELS[CONDITIONS[0]]} | {LABELS[CONDITIONS[1]]} | F | p | ng2 |",
             "|---|---|---|---|---|---|---|"]
    for measure, (name, unit, _) in MEASURES.items():
        lines.append(_row(analysis.comparison(measure), name, unit))
        lines.append(_row(analysis.comparison(measure, "trials"), f"{name}, per trial", unit))
    lines += ["", "Completed trials per condition: " + ", ".join(
        f"{LABELS[c]} {sum(t.completed for t in analysis.trials if t.condition == c)} / "
        f"{sum(t.condition == c for t in analysis.trials)}" for c in CONDITIONS) + ".", ""]
    if any(t.subtasks is not None for t in analysis.trials):
        lines += ["Subtasks done in order by the end of a trial, per trial: " + "; ".join(
            f"{LABELS[c]} " + ", ".join(str(t.subtasks) for t in analysis.trials if t.condition == c)
            for c in CONDITIONS) + ".", ""]
    if any(t.off_table for t in analysis.trials):
        lines += ["Trials that ended with an object off the table: " + ", ".join(
            f"{LABELS[c]} {sum(bool(t.off_table) for t in analysis.trials if t.condition == c)}"
            for c in CONDITIONS) + ".", ""]
    for measure in MEASURES:
        figure(analysis, measure, out / f"{measure}.png")
        lines.append(f"![{MEASURES[measure][0]}]({measure}.png)")
    lines.append("")
    if analysis.scales:
        lines += ["## Questionnaire", "", "| scale | items | Cronbach's alpha (95 % CI) |", "|---|---|---|"]
        lines += [f"| {r.scale} | {r.items} | {_num(r.alpha)} ({_num(r.ci[0])}, {_num(r.ci[1])}) |"
                  for r in analysis.reliability]
        lines += ["", ("Scale scores (mean of the items, reverse-scored items recoded), mean ± SD (median) over "
                       "participants: repeated-measures ANOVA and Wilcoxon signed-rank test."), "",
                  f"| scale | n | {LABELS[CONDITIONS[0]]} | {LABELS[CONDITIONS[1]]} | F | p | ng2 | Wilcoxon p |",
                  "|---|---|---|---|---|---|---|---|"]
        lines += [_row(c, c.measure) for c in analysis.scales]
        lines.append("")
    return write_text_atomic(out / "report.md", "\n".join(lines))
