"""Interleaved timing shared by the benchmark scripts (run them as ``python benchmarks/<name>.py``)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def interleaved(contenders: dict[str, Callable[[], None]], rounds: int, per_round: int | dict[str, int]
                ) -> dict[str, np.ndarray]:
    """Per-call seconds of each contender, measured in alternating blocks.

    Each round times a block of calls of every contender in turn, starting one contender later each round, so
    a load change on the machine hits all of them alike.

    Args:
        contenders: name -> the call to time.
        rounds: number of rounds.
        per_round: calls per block, for all contenders or per name.
    """
    times: dict[str, list[float]] = {k: [] for k in contenders}
    names = list(contenders)
    for r in range(rounds):
        for name in names[r % len(names):] + names[: r % len(names)]:
            fn = contenders[name]
            for _ in range(per_round if isinstance(per_round, int) else per_round[name]):
                t0 = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t0)
    return {k: np.array(v) for k, v in times.items()}
