"""Values of command-line arguments: argparse types that refuse what a stage would choke on, by the flag's name.

A flag's value is checked when it is parsed (a seed in range, a count >= 1, a finite number), so a wrong one is
answered with argparse's one-line error naming the flag, before any work starts.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

from ula.errors import ConfigError

MAX_SEED = 2**31 - 1
"""Largest seed (numpy takes up to 2^32 - 1; stages add offsets to a run's seed)."""


def int_in(low: int, high: int | None = None) -> Callable[[str], int]:
    """argparse type: an integer in [low, high] (no upper bound when ``high`` is None)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be in [{low}, {high}], got {value}" if high is not None
                                             else f"must be >= {low}, got {value}")
        return value
    return parse


def finite_float(low: float | None = None, high: float | None = None, *, above: bool = False, below: bool = False
                 ) -> Callable[[str], float]:
    """argparse type: a finite float, at least ``low`` (above it, with ``above``) and at most ``high`` (below it,
    with ``below``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text}")
        if low is not None and (value <= low if above else value < low):
            raise argparse.ArgumentTypeError(f"must be {'>' if above else '>='} {low:g}, got {value:g}")
        if high is not None and (value >= high if below else value > high):
            raise argparse.ArgumentTypeError(f"must be {'<' if below else '<='} {high:g}, got {value:g}")
        return value
    return parse


seed = int_in(0, MAX_SEED)
"""argparse type of a seed."""
count = int_in(1)
"""argparse type of a count (>= 1)."""


def writable_dir(path: Path, flag: str = "--out") -> Path:
    """``path`` as a directory this process can write into, made if missing; else a :class:`ConfigError`."""
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{flag} {path} is a file, not a directory; name a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{flag} {path} cannot be created ({exc.strerror}); name a writable directory") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {path} is not writable; name a writable directory")
    return path
