"""Session logs: one JSON-lines file per teleoperation session, one line per control step.

Format (``format = "ula-teleop-log"``, version 1), every line one JSON object with a ``type``:

- ``header`` (first line): ``env_id``, ``mapping`` ("latent" / "end-effector"), ``modes``, ``decoders`` (files),
  ``device``, ``control_hz``, ``deadband`` (of the stick), ``safety`` (the limits), ``started`` (ISO time),
  ``ula_version``.
- ``step`` (one per control step, i.e. decision; a non-finite number is written as ``null``): ``k`` (step index), ``t`` (s since the session started, wall
  clock), ``sim_time`` (robot clock, s), ``stick`` (raw stick, right/up, before deadband), ``u`` (the input the
  mapping used: z for latent actions, the 2-D stick for the end-effector baseline), ``mode``, ``toggles`` (button
  presses this step, e.g. ``["toggle", "gripper"]``), ``gripper`` ("open"/"closed"), ``stopped`` (stop button
  latched), ``watchdog`` (why motion is blocked, "" if it is not), ``q`` (rad), ``qd_cmd`` (mapping output, rad/s),
  ``qd_sent`` (after the safety layer, rad/s), ``limits`` (safety limits that acted), ``ee`` (m), ``obs`` (task
  state s), ``info`` (the task env's ``info()``: e.g. objects off the table, Household's subtasks; empty on a real
  arm), ``late`` (how late the step started, s).
- ``end`` (last line, absent if the process died): ``reason`` ("quit", "duration", "interrupted", ...),
  ``steps``, ``t``.

Read it with :func:`read_log` or any JSON-lines reader (``pandas.read_json(path, lines=True)``). :func:`read_log`
checks the fields the metrics and the study analysis use (the header's ``format_version``, ``control_hz``,
``deadband``, ``study``; a step's ``k``, ``t``, ``stick``, ``u``, ``toggles``, ``info``; the end's ``reason``,
``steps``, ``t``) and the order of the lines (the header first; steps numbered 0, 1, ... without a gap, with
``stick``s of one length; at most one end, after every step, counting them). A file that breaks them is refused
with the line it breaks at, as is any line that is not UTF-8, not JSON or not a record: a lost or altered line
would otherwise change the measures silently. The one exception is the last line. The writer writes and flushes
whole lines, so a process that died mid-write (the case of a log without an end) leaves at most its final line
cut off: a last line that is not valid JSON is left out with a :class:`CutLogWarning` (``ula study`` prints it
as one ``ula: warning:`` line and goes on).
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import pydantic
from pydantic import BaseModel, ConfigDict, Field

import ula
from ula.errors import ArtifactError
from ula.settings import message

FORMAT = "ula-teleop-log"
FORMAT_VERSION = 1


def _number(x: float) -> float | None:
    """A JSON number; non-finite values (a faulty device's NaN) become null."""
    x = float(x)
    return round(x, 6) if np.isfinite(x) else None


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return [_number(x) for x in value.reshape(-1)]
    if isinstance(value, (np.floating, float)):
        return _number(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


class SessionLog:
    """Writer of one session's log. Lines are flushed as written, so a crash keeps every finished step.

    Args:
        path: the file to write (parent folders are created).
        header: the header's fields (``type``, ``format``, ``format_version``, ``started``, ``ula_version``
            are added).
    """

    def __init__(self, path: Path, header: dict[str, Any]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("w", encoding="utf-8")
        self.steps = 0
        head = {"type": "header", "format": FORMAT, "format_version": FORMAT_VERSION,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "ula_version": ula.__version__, **header}
        self._write(head)

    def _write(self, record: dict[str, Any]) -> None:
        self._f.write(json.dumps({k: _plain(v) for k, v in record.items()}, allow_nan=False) + "\n")
        self._f.flush()

    def step(self, **fields: Any) -> None:
        """Append one control step (see the module docstring for the fields)."""
        self._write({"type": "step", **fields})
        self.steps += 1

    def end(self, reason: str, t: float) -> None:
        """Write the closing line and close the file."""
        if not self._f.closed:
            self._write({"type": "end", "reason": reason, "steps": self.steps, "t": t})
            self._f.close()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def session_path(log_dir: Path, env_name: str, mapping: str) -> Path:
    """A new log file name ``<env>__<mapping>__<YYYYmmdd-HHMMSS>.jsonl`` in ``log_dir``."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path(log_dir) / f"{env_name}__{mapping}__{stamp}.jsonl"
    i = 1
    while path.exists():
        path = Path(log_dir) / f"{env_name}__{mapping}__{stamp}-{i}.jsonl"
        i += 1
    return path


class CutLogWarning(UserWarning):
    """A session log's last line is cut off (its process died mid-write) and was left out."""


_RECORD = ConfigDict(extra="allow", strict=True, allow_inf_nan=False)
"""Records are JSON as the writer makes it: no strings for numbers, no NaN (the writer writes null), and fields
other than those checked are kept as they are."""


class _Header(BaseModel):
    model_config = _RECORD
    format_version: int
    mapping: str = ""
    control_hz: Annotated[float, Field(gt=0)] = 10.0
    deadband: Annotated[float, Field(ge=0, lt=1)] = 0.1
    study: dict[str, Any] | None = None


class _Info(BaseModel):
    model_config = _RECORD
    off_table: Annotated[int, Field(ge=0)] | None = None
    subtasks: dict[str, bool] | None = None


class _Step(BaseModel):
    model_config = _RECORD
    k: Annotated[int, Field(ge=0)] | None = None
    t: float
    stick: Annotated[list[float | None], Field(min_length=1)]
    u: list[float | None]
    toggles: list[str] = []
    info: _Info | None = None


class _End(BaseModel):
    model_config = _RECORD
    reason: str
    steps: Annotated[int, Field(ge=0)]
    t: float


_MODELS: dict[str, type[BaseModel]] = {"header": _Header, "step": _Step, "end": _End}


def read_log(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any] | None]:
    """Read and check a session log (see the module docstring for what is checked, and the cut last line).

    Returns:
        The header, the step records in order, and the end record (None if the session did not end cleanly).

    Raises:
        ArtifactError: the file is missing, empty, not a session log, of a newer format, or damaged (the message
            names the line).
    """
    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"session log {path} does not exist")
    if path.is_dir():
        raise ArtifactError(f"session log {path} is a folder, not a file")
    header: dict[str, Any] | None = None
    steps: list[dict[str, Any]] = []
    end, end_line = None, 0
    for n, rec in _records(path):
        where = f"session log {path}:{n}"
        kind = rec.get("type") if isinstance(rec, dict) else None
        if header is None:
            if kind != "header":
                raise ArtifactError(f"{path} is not a ula teleop session log (first line is no header)")
            if rec.get("format") != FORMAT:
                raise ArtifactError(f"{path} is not a ula teleop session log (its header's format is "
                                    f"{rec.get('format')!r}, not {FORMAT!r})")
            version = rec.get("format_version")
            if isinstance(version, int) and not isinstance(version, bool) and not 1 <= version <= FORMAT_VERSION:
                raise ArtifactError(f"session log {path} has format version {version}; this ula reads "
                                    f"1..{FORMAT_VERSION}")
            _check(rec, "header", where)
            header = rec
            continue
        if not isinstance(rec, dict):
            raise ArtifactError(f"{where}: a line must be a JSON object (a record), got {_short(rec)}")
        if kind not in _MODELS:
            raise ArtifactError(f"{where}: unknown record type {_short(kind)}; a session log holds "
                                f"{', '.join(_MODELS)} records")
        if kind == "header":
            raise ArtifactError(f"{where}: a second header (two logs joined into one file?)")
        if end is not None:
            raise ArtifactError(f"{where}: a {kind} record after the end record (line {end_line})")
        _check(rec, kind, where)
        if kind == "step":
            if rec.get("k") is not None and rec["k"] != len(steps):
                raise ArtifactError(f"{where}: step k = {rec['k']} where step {len(steps)} comes next (lines lost "
                                    "or reordered)")
            if steps and len(rec["stick"]) != len(steps[0]["stick"]):
                raise ArtifactError(f"{where}: step.stick has {len(rec['stick'])} values, the steps before it "
                                    f"{len(steps[0]['stick'])}")
            steps.append(rec)
        else:
            if rec["steps"] != len(steps):
                raise ArtifactError(f"{where}: the end record counts {rec['steps']} steps, the log holds "
                                    f"{len(steps)} (lines lost?)")
            end, end_line = rec, n
    if header is None:
        raise ArtifactError(f"{path} is empty")
    return header, steps, end


def _check(rec: dict[str, Any], kind: str, where: str) -> None:
    """Validate one record's fields (:data:`_MODELS`); an error names the line and each wrong field."""
    model = _MODELS[kind]
    try:
        model.model_validate(rec)
    except pydantic.ValidationError as exc:
        raise ArtifactError(f"{where}: {message(exc, kind, model)}") from None


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def _records(path: Path) -> Iterator[tuple[int, Any]]:
    """The parsed lines of ``path`` with their line numbers (blank lines skipped). A line that is not valid JSON
    is an error unless it is the last: then it is taken as cut off by a crash, left out with a warning."""
    cut: tuple[int, str] | None = None
    first = True
    with path.open("rb") as f:
        for n, raw in enumerate(f, 1):
            if not raw.strip():
                continue
            if cut is not None:
                raise ArtifactError(f"session log {path}:{cut[0]} is damaged ({cut[1]}) and more lines follow it; "
                                    "restore the file from a copy, or leave the session out")
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:  # the writer writes ASCII: bytes like these are damage, not a cut
                if first:
                    raise ArtifactError(f"{path} is not a ula teleop session log (not UTF-8 text)") from None
                raise ArtifactError(f"session log {path}:{n} is not UTF-8 text ({exc.reason} at byte "
                                    f"{exc.start + 1} of the line)") from None
            try:
                rec = json.loads(text)
            except (ValueError, RecursionError) as exc:
                if first:
                    raise ArtifactError(f"{path} is not a ula teleop session log (first line is not JSON)") from None
                cut = (n, f"not valid JSON: {getattr(exc, 'msg', exc)}")
                continue
            first = False
            yield n, rec
    if cut is not None:
        warnings.warn(f"session log {path}:{cut[0]} is cut off (the session's process died while writing it); "
                      "read without that line", CutLogWarning, stacklevel=3)
