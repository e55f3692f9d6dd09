"""User-study metrics of a session log, as in the paper.

- **Total Time**: from the first control step to the end of the last one, s.
- **Control Time**: time the stick is outside its deadband (raw ``stick`` norm > the header's ``deadband``),
  summed over steps (each step lasts until the next one starts; the last lasts one period), s.
- **Consistency**: mean over successive steps that both have a non-zero input ``u`` of
  (u_{t-1} . u_t) / (|u_{t-1}| |u_t|); 1 means the person kept pushing the same way. NaN when no such pair.
- **Mode switches**: toggle-button presses (latent space or end-effector mode).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ula.errors import ArtifactError
from ula.teleop.session_log import read_log


@dataclass(frozen=True)
class SessionMetrics:
    """Metrics of one session.

    Attributes:
        path: the log file.
        mapping: "latent" or "end-effector".
        total_time: s.
        control_time: s.
        consistency: mean cosine, in [-1, 1] (NaN if undefined).
        mode_switches: count.
        steps: control steps logged.
    """

    path: str
    mapping: str
    total_time: float
    control_time: float
    consistency: float
    mode_switches: int
    steps: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def session_metrics(header: dict[str, Any], steps: Sequence[dict[str, Any]], path: str = "") -> SessionMetrics:
    """Compute the metrics of one session from its header and step records (see :func:`read_log`)."""
    period = 1.0 / float(header.get("control_hz", 10.0))
    deadband = float(header.get("deadband", 0.1))
    if not steps:
        return SessionMetrics(path, header.get("mapping", ""), 0.0, 0.0, float("nan"), 0, 0)
    t = np.array([s["t"] for s in steps], dtype=np.float64)
    durations = np.append(np.diff(t), period)
    stick = np.array([s["stick"] for s in steps], dtype=np.float64).reshape(len(steps), -1)
    pressed = np.linalg.norm(stick, axis=1) > deadband
    cosines = []
    for prev, cur in itertools.pairwise(steps):
        a, b = np.asarray(prev["u"], dtype=np.float64), np.asarray(cur["u"], dtype=np.float64)
        na, nb = np.linalg.norm(a), np.linalg.norm(b)
        if a.shape == b.shape and na > 0 and nb > 0:
            cosines.append(float(a @ b) / (na * nb))
    switches = sum(s.get("toggles", []).count("toggle") for s in steps)
    return SessionMetrics(
        path=path,
        mapping=str(header.get("mapping", "")),
        total_time=float(t[-1] - t[0] + period),
        control_time=float(durations[pressed].sum()),
        consistency=float(np.mean(cosines)) if cosines else float("nan"),
        mode_switches=int(switches),
        steps=len(steps),
    )


def metrics_of_logs(paths: Sequence[Path]) -> list[SessionMetrics]:
    """Metrics of each session log file, every file read and checked (:func:`read_log`) before any is measured.

    Raises:
        ArtifactError: a file is not a readable session log, or is one that was never a session
            (:func:`require_a_session`).
    """
    logs = [(Path(p), read_log(Path(p))) for p in paths]
    for p, (_, steps, end) in logs:
        require_a_session(p, steps, end)
    return [session_metrics(header, steps, str(p)) for p, (header, steps, _) in logs]


def require_a_session(path: Path, steps: Sequence[dict[str, Any]], end: dict[str, Any] | None) -> None:
    """Refuse a log of a header alone: its process died before the first control step, so the log measures
    nothing (its zero times would be the best session of a study). A session that ended before its first step
    (quit at once, or a goal reached at the start) has an end record, and is measured: it took no time."""
    if not steps and end is None:
        raise ArtifactError(f"session log {path} holds only a header (no control step, no end record: its process "
                            "died before the session began); there is nothing to measure: leave it out")


def format_table(rows: Sequence[SessionMetrics]) -> str:
    """A plain-text table of the metrics, one row per session and a mean row when there are several."""
    head = f"{'session':<40} {'mapping':<13} {'total s':>8} {'control s':>9} {'consist.':>8} {'switches':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        name = Path(r.path).name if r.path else "-"
        lines.append(f"{name[-40:]:<40} {r.mapping:<13} {r.total_time:>8.1f} {r.control_time:>9.1f} "
                     f"{r.consistency:>8.3f} {r.mode_switches:>8d}")
    if len(rows) > 1:
        cons = [r.consistency for r in rows if np.isfinite(r.consistency)]
        lines.append(f"{'mean':<40} {'':<13} {np.mean([r.total_time for r in rows]):>8.1f} "
                     f"{np.mean([r.control_time for r in rows]):>9.1f} "
                     f"{(np.mean(cons) if cons else float('nan')):>8.3f} "
                     f"{np.mean([r.mode_switches for r in rows]):>8.1f}")
    return "\n".join(lines)
