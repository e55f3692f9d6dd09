"""Bad input to ``ula study`` and its session logs: one ``ula: error:`` line, exit status 2, no traceback, and never
a wrong result with exit status 0 (docs/errors.md, rows session-log-*, likert-*, missing-extra-study).

The command runs in this process (``ula.cli.main``), as in tests/test_errors.py. Logs are written by the real
writer (:class:`SessionLog`) and then damaged line by line, as a crash, a bad disk or a hand edit would.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import assert_one_line_error

from ula.cli import main
from ula.study.design import CONDITIONS
from ula.teleop.session_log import SessionLog

HZ = 10.0
STEPS = 30
"""The logs' control steps at HZ: a Total Time of 3.0 s."""
LIKERT_HEAD = "participant,condition,scale,item,reversed,response\n"


def ula(capsys, *argv: str) -> str:
    """Run ``ula ARGV``; assert the one-line error and exit status 2; return the line."""
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return assert_one_line_error(subprocess.CompletedProcess(argv, code, captured.out, captured.err))


def write_log(path: Path, study: dict | None = None, steps: int = STEPS) -> list[str]:
    """A session log of ``steps`` steps with the stick held right, ended cleanly; returns its lines."""
    header = {"env_id": "ula/Opening-v0", "mapping": "latent", "control_hz": HZ, "deadband": 0.1, "study": study}
    log = SessionLog(path, header)
    for k in range(steps):
        log.step(k=k, t=k / HZ, stick=[0.5, 0.0], u=[0.5, 0.0], toggles=[], info={"off_table": 0})
    log.end("completed", steps / HZ)
    return path.read_text().splitlines(keepends=True)


def damaged(tmp_path: Path, edit) -> Path:
    """A log whose lines ``edit`` changed (``edit(lines)`` returns the new lines, text or bytes)."""
    path = tmp_path / "s.jsonl"
    lines = edit(write_log(path))
    path.write_bytes(b"".join(x if isinstance(x, bytes) else x.encode() for x in lines))
    return path


def step_line(k: int, **fields) -> str:
    record = {"type": "step", "k": k, "t": k / HZ, "stick": [0.5, 0.0], "u": [0.5, 0.0], "toggles": []}
    record.update(fields)
    return json.dumps(record) + "\n"


def replaced(n: int, text: str):
    """An edit that puts ``text`` in place of line ``n`` (1-based; the header is line 1, step k is line k + 2)."""
    return lambda lines: lines[:n - 1] + [text] + lines[n:]


def metrics_json(capsys, path: Path) -> tuple[list[dict], str]:
    assert main(["study", "metrics", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err


# ----- session-log-damaged-line: a line in the middle cannot be read -----
def test_a_damaged_line_with_lines_after_it_is_refused_not_the_rest_dropped(capsys, tmp_path):
    rows, _ = metrics_json(capsys, damaged(tmp_path, lambda lines: lines))
    assert rows[0]["total_time"] == pytest.approx(3.0)
    path = damaged(tmp_path, lambda lines: lines[:3] + [lines[3][:20] + "\n"] + lines[4:])
    line = ula(capsys, "study", "metrics", path)
    assert f"session log {path}:4 is damaged (not valid JSON" in line and "more lines follow it" in line


# ----- session-log-cut-last-line: the process died mid-write; the log is read without that line -----
@pytest.mark.parametrize("cut", ["end", "step"])
def test_a_cut_last_line_is_left_out_with_one_warning(capsys, tmp_path, cut):
    def edit(lines):
        if cut == "end":  # the end record half written
            return lines[:-1] + [lines[-1][:15]]
        return lines[:-1] + [step_line(STEPS)[:25]]  # the process died writing a step: no end record
    path = damaged(tmp_path, edit)
    rows, err = metrics_json(capsys, path)
    assert rows[0]["total_time"] == pytest.approx(3.0) and rows[0]["steps"] == STEPS
    warning = (f"ula: warning: session log {path}:{STEPS + 2} is cut off (the session's process died while writing "
               "it); read without that line")
    assert err.strip().splitlines() == [warning]


# ----- session-log-malformed: one line naming the file and the line -----
@pytest.mark.parametrize("edit, fragment", [
    (replaced(4, "[1, 2]\n"), ":4: a line must be a JSON object (a record), got [1, 2]"),
    (replaced(4, '"step"\n'), ":4: a line must be a JSON object"),
    (replaced(4, step_line(2, t="0.2")), ":4: step.t: input should be a valid number, got '0.2'"),
    (replaced(4, step_line(2, t=True)), ":4: step.t: input should be a valid number, got True"),
    (replaced(4, step_line(2).replace('"t": 0.2', '"t": NaN')), ":4: step.t: input should be a finite number"),
    (replaced(4, step_line(2, stick=0.5)), ":4: step.stick: input should be a valid list, got 0.5"),
    (replaced(4, step_line(2, stick=[0.5, "x"])), ":4: step.stick.1: input should be a valid number"),
    (replaced(4, step_line(2, stick=[0.5, 0.0, 0.0])), ":4: step.stick has 3 values, the steps before it 2"),
    (replaced(4, step_line(2, u=None)), ":4: step.u: input should be a valid list"),
    (replaced(4, step_line(2, toggles="toggle")), ":4: step.toggles: input should be a valid list"),
    (replaced(4, step_line(2, info={"off_table": "two"})), ":4: step.info.off_table: input should be a valid integer"),
    (replaced(4, '{"type": "step", "k": 2}\n'), ":4: step.t: field required; step.stick: field required"),
    (replaced(4, '{"type": "event"}\n'), ":4: unknown record type 'event'"),
    (replaced(4, '{"k": 2}\n'), ":4: unknown record type None"),
    (lambda lines: lines[:3] + lines[4:], ":4: step k = 3 where step 2 comes next (lines lost or reordered)"),
    (lambda lines: lines[:-2] + lines[-1:], f":{STEPS + 1}: the end record counts {STEPS} steps, the log holds"),
    (lambda lines: lines[:4] + lines[:1] + lines[4:], ":5: a second header"),
    (lambda lines: lines + [step_line(STEPS)], f":{STEPS + 3}: a step record after the end record"),
    (replaced(1, json.dumps({"type": "header", "format": "ula-teleop-log", "format_version": 1, "control_hz": 0})
              + "\n"), ":1: header.control_hz: input should be greater than 0, got 0"),
    (replaced(1, json.dumps({"type": "header", "format": "ula-teleop-log", "format_version": 99}) + "\n"),
     "has format version 99; this ula reads 1..1"),
    (replaced(1, json.dumps({"type": "header", "format": "other-log", "format_version": 1}) + "\n"),
     "is not a ula teleop session log (its header's format is 'other-log', not 'ula-teleop-log')"),
    (replaced(1, "[1]\n"), "is not a ula teleop session log (first line is no header)"),
    (replaced(1, "\n\n{not json\n"), "is not a ula teleop session log (first line is not JSON)"),
    (replaced(1, b"\x89HDF\r\n\x1a\n"), "is not a ula teleop session log (not UTF-8 text)"),
    (replaced(4, b'{"type": "step", "k": 2, "t": 0.2, "mode": "\xff"}\n'), ":4 is not UTF-8 text"),
    (lambda lines: lines[:-1] + [b"\xff\xfe"], f":{STEPS + 2} is not UTF-8 text"),
    (lambda lines: lines[:1], "holds only a header (no control step, no end record"),
])
def test_a_malformed_log_is_one_line_naming_the_file(capsys, tmp_path, edit, fragment):
    path = damaged(tmp_path, edit)
    line = ula(capsys, "study", "metrics", path)
    assert str(path) in line and fragment in line, line


def test_a_session_that_ended_before_its_first_step_is_measured(capsys, tmp_path):
    """(Unlike a header alone: quit at once, or a goal reached at the start, took no time.)"""
    path = damaged(tmp_path, lambda lines: lines[:1] + ['{"type": "end", "reason": "quit", "steps": 0, "t": 0.0}\n'])
    rows, err = metrics_json(capsys, path)
    assert rows[0]["steps"] == 0 and rows[0]["total_time"] == 0.0 and not err


def test_a_folder_as_a_log_is_one_line(capsys, tmp_path):
    assert "is a folder, not a file" in ula(capsys, "study", "metrics", tmp_path)


# ----- session-log-in-study: the analysis reads the logs the same way -----
def write_study(folder: Path, participants: int = 2) -> list[Path]:
    paths = []
    for i in range(participants):
        for condition in CONDITIONS:
            pid = f"P{i + 1:02d}"
            path = folder / pid / f"{condition}-1.jsonl"
            write_log(path, {"participant": pid, "condition": condition, "trial": 1, "practice": False},
                      steps=STEPS + 5 * i + (10 if condition == "end-effector" else 0))
            paths.append(path)
    return paths


@pytest.mark.parametrize("edit, fragment", [
    (lambda lines: lines[:3] + [lines[3][:20] + "\n"] + lines[4:], ":4 is damaged (not valid JSON"),
    (replaced(4, "[1, 2]\n"), ":4: a line must be a JSON object"),
    (replaced(4, step_line(2, t="0.2")), ":4: step.t: input should be a valid number"),
    (replaced(4, b'{"type": "step"\xff}\n'), ":4 is not UTF-8 text"),
    (lambda lines: lines[:1], "holds only a header"),
])
def test_analyze_refuses_a_malformed_log_of_the_study(capsys, tmp_path, edit, fragment):
    paths = write_study(tmp_path / "logs")
    lines = edit(paths[1].read_text().splitlines(keepends=True))
    paths[1].write_bytes(b"".join(x if isinstance(x, bytes) else x.encode() for x in lines))
    line = ula(capsys, "study", "analyze", tmp_path / "logs", "--out", tmp_path / "report")
    assert str(paths[1]) in line and fragment in line, line
    assert not (tmp_path / "report").exists()


def test_analyze_of_a_file_is_one_line(capsys, tmp_path):
    path = write_study(tmp_path / "logs")[0]
    assert "is a file; name the folder" in ula(capsys, "study", "analyze", path)


# ----- likert-*: the questionnaire CSV -----
@pytest.mark.parametrize("rows, fragment", [
    (LIKERT_HEAD + "P01,ours,ease,1\n", "likert.csv:2: 4 fields where the header has 6"),
    (LIKERT_HEAD + "P01,ours,ease,1,0,5,7\n", "likert.csv:2: 7 fields where the header has 6"),
    (LIKERT_HEAD + "P01,ours,ease,1,0,5\nP01,ours,ease,2,1,five\n",
     "likert.csv:3: response must be a whole number 1..7, got 'five'"),
    (LIKERT_HEAD + "P01,ours,ease,1,0,4.5\n", "likert.csv:2: response must be a whole number 1..7, got '4.5'"),
    (LIKERT_HEAD + "P01,ours,ease,1,0,9\n", "likert.csv:2: response 9 is outside 1..7"),
    (LIKERT_HEAD + "P01,ours,ease,1,0,0\n", "likert.csv:2: response 0 is outside 1..7"),
    (LIKERT_HEAD + "P01,telepathy,ease,1,0,5\n", "likert.csv:2: unknown condition 'telepathy'"),
    (LIKERT_HEAD + "P01,ours,ease,1,maybe,5\n", "likert.csv:2: reversed must be 1 or 0 (true/false, yes/no)"),
    (LIKERT_HEAD + ",ours,ease,1,0,5\n", "likert.csv:2: the participant is empty"),
    (LIKERT_HEAD + "P01,ours,ease,1,0,5\nP01,ours,ease,1,0,3\n",
     "likert.csv:3: a second answer of P01 to ease item 1 under ours (the first is on line 2)"),
    ("participant,condition,scale,item,response\nP01,ours,ease,1,5\n", "likert.csv: missing column(s) reversed"),
    ("", "likert.csv is empty"),
    (LIKERT_HEAD, "likert.csv holds no answers"),
    (LIKERT_HEAD.encode() + b"P\xe9,ours,ease,1,0,5\n", "likert.csv:2: not UTF-8 text"),
    (LIKERT_HEAD + 'P01,ours,ease,1,0,"5\n', "likert.csv:2: not readable as CSV (unexpected end of data)"),
    (LIKERT_HEAD + 'P01,ours,ease,1,0,5\nP01,ours,ease,2,1,"3"x\n', "likert.csv:3: not readable as CSV"),
])
def test_a_bad_questionnaire_is_one_line_naming_the_row(capsys, tmp_path, rows, fragment):
    write_study(tmp_path / "logs")
    csv_path = tmp_path / "likert.csv"
    csv_path.write_bytes(rows if isinstance(rows, bytes) else rows.encode())
    line = ula(capsys, "study", "analyze", tmp_path / "logs", "--likert", csv_path, "--out", tmp_path / "report")
    assert fragment in line, line
    assert not (tmp_path / "report").exists()


def test_a_questionnaire_with_a_byte_order_mark_is_read(tmp_path):
    from ula.study.analyze import read_likert

    path = tmp_path / "likert.csv"
    path.write_bytes(b"\xef\xbb\xbf" + (LIKERT_HEAD + "P01,ours,ease,1,TRUE,2\n").encode())
    assert read_likert(path) == [{"participant": "P01", "condition": "ours", "scale": "ease", "item": "1",
                                  "score": 6.0}]


# ----- missing-extra-study: no pingouin, found before any work -----
def test_study_run_without_the_extra_is_refused_before_any_trial(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pingouin", None)  # what `import pingouin` meets where it is not installed
    out = tmp_path / "study"
    line = ula(capsys, "study", "run", "opening", "--out", out, "--participants", "1", "--trials", "1",
               "--trial-s", "1")
    assert 'needs the optional extra: pip install -e ".[study]" (pingouin is not installed)' in line
    assert not out.exists()


@pytest.mark.parametrize("module", ["pingouin", "pandas"])
def test_study_analyze_without_the_extra_is_refused_before_any_work(capsys, tmp_path, monkeypatch, module):
    write_study(tmp_path / "logs")
    monkeypatch.setitem(sys.modules, module, None)
    line = ula(capsys, "study", "analyze", tmp_path / "logs", "--out", tmp_path / "report")
    assert 'needs the optional extra: pip install -e ".[study]"' in line
    assert not (tmp_path / "report").exists()
