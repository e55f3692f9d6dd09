"""The ``ula study`` subcommands (argument parsing only; the work is in the library).

    ula study metrics LOG [LOG ...] [--json]
    ula study analyze DIR [--likert CSV] [--out DIR]
    ula study run ENV --out DIR [--participants N] [--trials N] [--trial-s S] [--decoder FILE ...] [--candidates N]
                  [--seed N]
    ula study session --participant P03 [--env opening] [--out DIR] [--decoder FILE ...] [--device D] [--viewer V]
                      [--trials N] [--practice-s S] [--trial-s S] [--seed N]
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

from ula.arguments import count, finite_float, int_in, seed, writable_dir
from ula.files import run_lock
from ula.study.design import StudyDesign

DESIGN = StudyDesign()
"""The study design's defaults, which the flags of ``ula study run`` and ``ula study session`` start from."""


def add_parsers(sub: Any) -> None:
    """Add the ``study`` subcommand to the ``ula`` parser's subparsers."""
    s = sub.add_parser("study", help="user-study tools: metrics of teleop session logs, a study's analysis")
    ssub = s.add_subparsers(dest="study_command", required=True)
    m = ssub.add_parser("metrics", help="Total Time, Control Time, Consistency and mode switches of logs")
    m.add_argument("logs", type=Path, nargs="+", help="session log files (.jsonl)")
    m.add_argument("--json", action="store_true", help="print JSON instead of a table")
    a = ssub.add_parser("analyze", help="per-trial measures, within-subject tests, questionnaire, report.md")
    a.add_argument("folder", type=Path, help="folder of the study's session logs (searched recursively)")
    a.add_argument("--likert", type=Path, default=None,
                   help="questionnaire answers, CSV: participant,condition,scale,item,reversed,response")
    a.add_argument("--out", type=Path, default=None, help="report folder (default: FOLDER/analysis)")
    r = ssub.add_parser("run", help="the simulated study: a seeded population under both conditions, then the report")
    r.add_argument("env", help="task with a study trial (opening, pushing, household)")
    r.add_argument("--out", type=Path, default=Path("runs/study"), help="study folder (resumes)")
    r.add_argument("--participants", type=count, default=DESIGN.participants, help="number of simulated participants")
    r.add_argument("--trials", type=count, default=DESIGN.trials, help="trials per condition")
    r.add_argument("--trial-s", type=finite_float(0.0, above=True), default=DESIGN.trial_s,
                   help="a trial not finished after this long ends as not completed, s")
    r.add_argument("--decoder", type=Path, action="append", default=[],
                   help="decoder of Ours (give two to toggle); default: the one that ships for the task")
    r.add_argument("--candidates", type=int_in(3, 10_000), default=None,
                   help="cap on the latent inputs a participant weighs per look under Ours (default: 11 per latent "
                        "dimension; household's 2-D spaces: 121)")
    r.add_argument("--seed", type=seed, default=0, help="seed of the population, their stick noise and placements")
    ses = ssub.add_parser("session", help="one real participant: practice, trials and questionnaire per condition, "
                                        "in their counterbalanced order (resumes; docs/teleop.md)")
    ses.add_argument("--participant", required=True, help="participant id: P01, P02, ... (sets the order)")
    ses.add_argument("--env", default="opening", help="task with a study trial (opening, pushing, household)")
    ses.add_argument("--out", type=Path, default=Path("runs/study"), help="study folder (shared by all participants)")
    ses.add_argument("--decoder", type=Path, action="append", default=[],
                   help="decoder of Ours (give two to toggle); default: the one that ships for the task")
    ses.add_argument("--device", choices=("auto", "gamepad", "keyboard"), default="auto",
                   help="input device; auto: the gamepad if one is plugged in, else the keyboard")
    ses.add_argument("--viewer", choices=("auto", "native", "web", "none"), default="auto",
                   help="auto: native with a display, web (http://localhost:PORT/) without")
    ses.add_argument("--port", type=int_in(0, 65535), default=0, help="web view port (0: first free from 8080)")
    ses.add_argument("--trials", type=count, default=DESIGN.trials, help="trials per condition")
    ses.add_argument("--practice-s", type=finite_float(0.0, above=True), default=DESIGN.practice_s,
                   help="practice allowed before each condition, s")
    ses.add_argument("--trial-s", type=finite_float(0.0, above=True), default=DESIGN.trial_s,
                   help="a trial not finished after this long ends as not completed, s")
    ses.add_argument("--seed", type=seed, default=0, help="placement seed of the trials (trial k: SEED + k)")


def dispatch(args: argparse.Namespace) -> int:
    """Run ``ula study``; errors are :class:`ula.errors.UlaError` (the CLI prints them), and a session log's cut-off
    last line (:class:`ula.teleop.session_log.CutLogWarning`) one ``ula: warning:`` line each."""
    from ula.teleop.session_log import CutLogWarning

    with warnings.catch_warnings():
        warnings.simplefilter("always", CutLogWarning)
        shown = warnings.showwarning

        def show(message: Warning | str, category: type[Warning], *rest: Any, **kw: Any) -> None:
            if issubclass(category, CutLogWarning):
                print(f"ula: warning: {message}", file=sys.stderr)
            else:
                shown(message, category, *rest, **kw)

        warnings.showwarning = show
        return _dispatch(args)


def _dispatch(args: argparse.Namespace) -> int:
    if args.study_command == "metrics":
        from ula.teleop.metrics import format_table, metrics_of_logs

        rows = metrics_of_logs(args.logs)
        print(json.dumps([r.to_dict() for r in rows], indent=2) if args.json else format_table(rows))
        return 0
    if args.study_command == "session":
        return _session(args)
    from ula.study import analyze, report

    analyze.require_study_extra()  # before any trial runs or any log is read: the analysis at the end needs it
    if args.study_command == "run":
        from ula.study.design import StudyDesign
        from ula.study.simulate import SimulatedStudy, run_study

        study = SimulatedStudy(env=args.env, decoders=tuple(args.decoder), seed=args.seed,
                               design=StudyDesign(participants=args.participants, trials=args.trials,
                                                  trial_s=args.trial_s, placement_seed=args.seed))
        if args.candidates is not None:
            study = replace(study, human=replace(study.human, max_candidates=args.candidates))
        out = writable_dir(args.out)
        with run_lock(out):
            trials = analyze.trial_results(run_study(study, out))
        result = analyze.analyze(trials)
        path = report.write_report(result, out / "analysis", title=f"Simulated user study: {study.env}")
    else:
        trials = analyze.trial_results(analyze.study_logs(args.folder))
        likert = analyze.read_likert(args.likert) if args.likert is not None else None
        result = analyze.analyze(trials, likert)
        path = report.write_report(result, writable_dir(args.out or args.folder / "analysis"))
    for measure in ("total_time", "consistency"):
        c = result.comparison(measure)
        print(f"{analyze.MEASURES[measure][0]}: ours {c.means['ours']:.2f}, end-effector {c.means['end-effector']:.2f}"
              f"; F({c.df[0]},{c.df[1]}) = {c.f:.2f}, p = {c.p:.3g} (n = {c.n})")
    print(f"report: {path}")
    return 0


def _session(args: argparse.Namespace) -> int:
    """``ula study session``: 0 when the participant has finished, 130 when the session stopped early."""
    from ula.study.design import StudyDesign
    from ula.study.protocol import StudySession, likert_path, run_participant
    from ula.teleop.session import SessionConfig

    config = StudySession(participant=args.participant, env=args.env, decoders=tuple(args.decoder),
                          design=StudyDesign(trials=args.trials, practice_s=args.practice_s, trial_s=args.trial_s,
                                             placement_seed=args.seed),
                          session=SessionConfig(device=args.device, viewer=args.viewer, port=args.port, log_dir=None))
    out = writable_dir(args.out)
    with run_lock(out):
        outcome = run_participant(config, out)
    if not outcome.finished:
        print(f"study: {outcome.participant} stopped at {outcome.stopped}; run the same command again to go on "
              "there", file=sys.stderr)
        return 130
    print(f"study: {outcome.participant} done; when every participant is: ula study analyze {out} --likert "
          f"{likert_path(out)}")
    return 0
