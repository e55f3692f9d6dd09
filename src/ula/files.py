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


@contextlib.contextmanager
def run_lock(folder: Path) -> Iterator[None]:
    """Hold ``folder/.ula.lock`` for the block: a second ula writing into the same folder is refused at once
    (:class:`ula.errors.ConfigError`) instead of racing this one over its files. The operating system drops the
    lock when the process ends, a kill included, so a stale lock file never blocks a later run."""
    from filelock import FileLock, Timeout

    from ula.errors import ConfigError

    lock = FileLock(Path(folder) / ".ula.lock", timeout=0)
    try:
        lock.acquire()
    except Timeout:
        raise ConfigError(f"{folder} is in use by another ula process; wait for it to finish or use another "
                          "--out") from None
    try:
        yield
    finally:
        lock.release()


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


def save_data(path: Path, tree: Any) -> Path:
    """Write ``tree`` (dicts with string or integer keys, lists, tuples, None, bools, ints, floats, strings, numpy arrays and
    torch tensors) as a torch file that :func:`load_data` reads back without running code; atomic.

    Run folders are shared between people and machines, so nothing ula reads back may carry code: pickles, SB3's
    own files and ``torch.load(weights_only=False)`` all execute what a crafted file asks for. Numpy arrays are
    stored as tensors (every dtype ula uses has a torch twin) and come back as arrays. Any other object raises
    ``TypeError`` before anything is written.
    """
    import io

    import torch

    buffer = io.BytesIO()  # serialised in memory: a full disk then raises OSError, not torch's RuntimeError
    torch.save(_pack(tree), buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())
    return Path(path)


def load_data(path: Path) -> Any:
    """The tree written by :func:`save_data`, read with ``torch.load(weights_only=True)``: torch's restricted
    unpickler builds tensors, containers and plain values only and refuses every other global (it raises
    ``pickle.UnpicklingError`` naming it) before anything from the file runs."""
    import warnings

    import torch

    with warnings.catch_warnings():  # a damaged file's pickle protocol draws a warning before the error it gets
        warnings.simplefilter("ignore", UserWarning)
        return _unpack(torch.load(path, map_location="cpu", weights_only=True))


_ARRAY = "__ndarray__"


def _pack(tree: Any) -> Any:
    import numpy as np
    import torch

    if isinstance(tree, dict):
        if not all(isinstance(k, (str, int)) for k in tree):
            raise TypeError(f"save_data: dict keys must be strings or integers, got {list(tree)[:5]}")
        return {k: _pack(v) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(_pack(v) for v in tree)
    if isinstance(tree, np.ndarray):
        return {_ARRAY: torch.from_numpy(np.ascontiguousarray(tree).copy())}
    if isinstance(tree, np.generic):
        return tree.item()
    if tree is None or isinstance(tree, (bool, int, float, str, torch.Tensor)):
        return tree
    raise TypeError(f"save_data: {type(tree).__name__} is not plain data")


def _unpack(tree: Any) -> Any:
    if isinstance(tree, dict):
        if set(tree) == {_ARRAY}:
            return tree[_ARRAY].numpy()
        return {k: _unpack(v) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(_unpack(v) for v in tree)
    return tree
