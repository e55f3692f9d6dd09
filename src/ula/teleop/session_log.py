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

Read it with :func:`read_log` or any JSON-lines reader (``pandas.read_json(path, lines=True)``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

import ula
from ula.errors import ArtifactError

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


def read_log(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any] | None]:
    """Read a session log.

    Returns:
        The header, the step records in order, and the end record (None if the session did not end cleanly).
    """
    path = Path(path)
    if not path.exists():
        raise ArtifactError(f"session log {path} does not exist")
    header: dict[str, Any] | None = None
    steps: list[dict[str, Any]] = []
    end = None
    for i, rec in enumerate(_records(path)):
        kind = rec.get("type")
        if i == 0:
            if kind != "header" or rec.get("format") != FORMAT:
                raise ArtifactError(f"{path} is not a ula teleop session log (first line is no header)")
            header = rec
        elif kind == "step":
            steps.append(rec)
        elif kind == "end":
            end = rec
    if header is None:
        raise ArtifactError(f"{path} is empty")
    return header, steps, end


def _records(path: Path) -> Iterator[dict[str, Any]]:
    with path.open(encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                yield json.loads(line)
            except json.JSONDecodeError as exc:
                if n == 1:
                    raise ArtifactError(f"{path} is not a ula teleop session log") from exc
                return  # a truncated last line (the process died mid-write): keep what came before
