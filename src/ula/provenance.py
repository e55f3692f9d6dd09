"""Outputs that know what made them.

Beside each stage output ``X`` a stamp ``X.made.json`` records the settings and the input files (by SHA-256)
the output was made from, and the SHA-256 of ``X`` itself. A stage reuses an existing output only when its stamp
matches the settings and inputs of this run and the output's bytes are still the ones stamped; otherwise it says
what changed and makes the output again. An output without a stamp (a crash between writing the output and its
stamp, or a run directory of an older ula) or with other bytes than stamped (damaged, or edited by hand) is made
again too, so a directory never silently serves a dataset or decoder other than the one its settings made.

Stamps and results also record the machine they were made on (:func:`machine`), for reading only: the same
settings give bit-identical outputs on one machine, but float results of training differ between CPUs whose
kernels differ (torch picks AVX2 or AVX-512 code at run time), so a result compared across days needs it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ula.files import write_json_atomic


def stamp_path(path: Path) -> Path:
    """Where the stamp of output ``path`` lives."""
    path = Path(path)
    return path.with_name(f"{path.name}.made.json")


def digest(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def changed_settings(saved: dict[str, Any], now: dict[str, Any], prefix: str = "",
                     ignore: Sequence[str] = ()) -> list[str]:
    """``"a.b: old -> new"`` for every setting that differs between two nested settings dicts, except the
    top-level names in ``ignore``; a field missing from ``saved`` (written by an older ula) counts as unchanged."""
    changed = []
    for key, value in now.items():
        if not prefix and key in ignore or key not in saved:
            continue
        if isinstance(value, dict) and isinstance(saved[key], dict):
            changed += changed_settings(saved[key], value, f"{prefix}{key}.")
        elif saved[key] != value:
            changed.append(f"{prefix}{key}: {saved[key]!r} -> {value!r}")
    return changed


PACKAGES = ("ula", "torch", "mujoco", "numpy", "stable-baselines3", "gymnasium")
"""Packages whose versions :func:`machine` records: the ones whose arithmetic makes the outputs."""


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


@functools.cache
def machine() -> dict[str, Any]:
    """What made an output besides its settings: CPU model and cores, the SIMD level torch's kernels run at,
    Python, the OS and the versions of :data:`PACKAGES`."""
    import torch

    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {"cpu": _cpu_model(), "cores": os.cpu_count(), "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "python": platform.python_version(), "platform": platform.platform(), "packages": versions}


def _busy_cpu_s() -> float | None:
    """CPU seconds every process of the machine has spent busy since boot (Linux ``/proc/stat``), or None."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
        ticks = [int(x) for x in fields]
    except (OSError, ValueError):
        return None
    # user, nice, system, idle, iowait, irq, softirq: busy is all but idle and iowait (steal, time the hypervisor
    # gave to other machines, is not this machine's work).
    return (sum(ticks[:7]) - ticks[3] - (ticks[4] if len(ticks) > 4 else 0)) / os.sysconf("SC_CLK_TCK")


def _own_cpu_s() -> float:
    import resource

    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                 resource.getrusage(resource.RUSAGE_CHILDREN)))


class CpuShare:
    """How much of the machine a run had: CPU seconds it used (this process and its finished children) and CPU
    seconds every other process used meanwhile. A wall time measured with others' CPU time beside it is not an idle
    machine's; results say which."""

    def __init__(self) -> None:
        self._busy, self._own = _busy_cpu_s(), _own_cpu_s()

    def read(self) -> dict[str, float | None]:
        own = _own_cpu_s() - self._own
        busy = _busy_cpu_s()
        others = None if busy is None or self._busy is None else max(busy - self._busy - own, 0.0)
        return {"this_run": round(own, 1), "other_processes": None if others is None else round(others, 1)}


SCENES = Path(__file__).parent / "envs" / "assets"
"""The built-in scenes' MuJoCo files: the arm's servos and contacts and every object (read as files, not imported)."""


@functools.cache
def simulation() -> str:
    """SHA-256 of the built-in scenes' files (:data:`SCENES`), names and bytes: a stamp made under other physics
    (other servo gains or contacts) does not stand for this simulation's output."""
    h = hashlib.sha256()
    for path in sorted(SCENES.glob("*.xml")):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _record(settings: dict[str, Any], inputs: Sequence[Path]) -> dict[str, Any]:
    return {"settings": json.loads(json.dumps(settings, default=str)),
            "inputs": {Path(p).name: digest(p) for p in inputs}, "simulation": simulation()}


def stamp(path: Path, settings: dict[str, Any], inputs: Sequence[Path] = ()) -> None:
    """Record that output ``path`` (already written) was made with ``settings`` from ``inputs``, and its hash."""
    write_json_atomic(stamp_path(path), {**_record(settings, inputs), "output": digest(path), "made_on": machine()})


def staleness(path: Path, settings: dict[str, Any], inputs: Sequence[Path] = (),
              may_be_gone: Sequence[Path] = ()) -> list[str]:
    """Why output ``path`` cannot be reused with ``settings`` and ``inputs``: empty when it exists, its bytes are
    those its stamp holds and the stamp matches; otherwise what differs (or that it is missing or has no stamp).

    An input of ``may_be_gone`` that no longer exists counts as the file whose hash the stamp recorded (for an
    output judged without being remade from it: a reproduction's cell whose dataset was not kept)."""
    path = Path(path)
    if not path.exists():
        return ["not made yet"]
    try:
        saved = json.loads(stamp_path(path).read_text())
        saved_settings, saved_inputs, saved_output = saved["settings"], saved["inputs"], saved.get("output")
    except (OSError, ValueError, KeyError, TypeError):
        return ["no record of the settings it was made with"]
    if not isinstance(saved_settings, dict) or not isinstance(saved_inputs, dict):
        return ["no record of the settings it was made with"]
    if saved_output is None:
        return ["its record (from an older ula) holds no hash of it"]
    if saved_output != digest(path):
        return ["its bytes are not the ones its record holds (damaged or changed since)"]
    if saved.get("simulation") != simulation():
        return ["made under another simulation (the scenes' MuJoCo files changed since, or its record predates them)"]
    gone = {Path(p) for p in may_be_gone if not Path(p).exists()}
    now = {Path(p).name: saved_inputs.get(Path(p).name, "unrecorded") if Path(p) in gone else digest(p)
           for p in (*inputs, *may_be_gone)}
    reasons = changed_settings(saved_settings, json.loads(json.dumps(settings, default=str)))
    if saved_inputs != now:
        names = sorted(set(saved_inputs) | set(now))
        reasons.append("inputs changed (" + ", ".join(n for n in names if saved_inputs.get(n) != now.get(n)) + ")")
    return reasons
