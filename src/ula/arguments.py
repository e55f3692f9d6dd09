"""Values of command-line arguments: argparse types that refuse what a stage would choke on, by the flag's name.

A flag's value is checked when it is parsed (a seed in range, a count >= 1, a finite number), so a wrong one is
answered with argparse's one-line error naming the flag, before any work starts.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from ula.errors import ConfigError
from ula.settings import MAX_SEED

T = TypeVar("T")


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
MAX_COUNT = 1_000_000
"""Largest count a flag takes (placements, workers, pairs, seeds, participants): beyond it a value is a typo, and
would only exhaust memory or time before any output."""
count = int_in(1, MAX_COUNT)
"""argparse type of a count, in [1, :data:`MAX_COUNT`]."""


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


def is_config_flag(arg: str) -> bool:
    """Whether a command-line word names a config field (``--pretrain.sac.n-steps``, ``--rollout.n_pairs=500``)."""
    return arg.startswith("--") and "." in arg.split("=", 1)[0]


def apply_config_flags(config: T, flags: list[str], prog: str) -> T:
    """``config`` with config-field flags applied (``--pretrain.sac.n-steps 3``; ``--help`` lists every field with
    its documentation and the value it has here), parsed by tyro and validated like any config.

    Raises:
        ConfigError: one line naming the flag, for an unknown field or a value of the wrong type or range.
        SystemExit: 0, after ``--help`` printed the fields.
    """
    import tyro

    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            return tyro.cli(type(config), default=config, args=flags, prog=prog)
    except SystemExit as exc:
        if not exc.code:
            print(out.getvalue(), end="")
            raise
        raise ConfigError(_tyro_message(out.getvalue(), prog)) from None


def _tyro_message(text: str, prog: str) -> str:
    """The message of one of tyro's boxed error reports, as one line."""
    lines = [line.strip(" │|") for line in text.splitlines()]
    lines = [line.strip() for line in lines if line.strip() and not set(line.strip()) <= set("-─╭╮╰╯━ ")]
    body = []
    for line in lines[1:] if len(lines) > 1 else lines:  # the first line is the box's title
        if line.lower().startswith(("argument helptext", "for full helptext", "usage")):
            break
        body.append(line)
    message = " ".join(" ".join(body).split()) or "invalid config flag"
    return f"{message} (see `{prog} --config-help`)"
