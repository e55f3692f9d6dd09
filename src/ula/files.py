"""Atomic file output: a file either holds the whole document or does not exist.

Every output is written to a temporary file in the same folder and renamed into place (``os.replace`` is atomic
on POSIX), so a process killed midway, or Ctrl-C, never leaves a half-written file behind. A folder output
(:func:`atomic_dir`) is built under a temporary name and renamed into place the same way.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed onto ``path`` when the block ends without error.

    The parent folder is created. On an error the temporary file is removed and ``path`` is left as it was.

    Example::

        with atomic_path(out / "decoder.pt") as tmp:
            torch.save(state, tmp)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_dir(path: Path) -> Iterator[Path]:
    """A temporary folder path beside ``path`` (not yet made) to build a folder output in; renamed onto ``path``
    when the block ends without error, replacing a previous folder of that name.

    On an error the temporary folder is removed and ``path`` is left as it was. A previous folder is moved aside
    before the rename and removed after it, so ``path`` only ever names a whole output (a kill between the two
    renames leaves the previous one aside under a dot-name, and no folder at ``path``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    old = path.with_name(f".{path.name}.{os.getpid()}.old")
    for stale in (tmp, old):
        shutil.rmtree(stale, ignore_errors=True)
    try:
        yield tmp
        if path.exists():
            path.rename(old)
        tmp.rename(path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (synced to disk before the rename); returns ``path``."""
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    return Path(path)


def write_json_atomic(path: Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically; returns ``path``.

    The document is serialised before anything is written, so an object that is not JSON leaves no file.
    """
    return write_text_atomic(path, json.dumps(obj, indent=2))
