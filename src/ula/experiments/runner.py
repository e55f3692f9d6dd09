"""Running a graph of tasks once each: on-disk caching, atomic outputs, a pool of workers.

A task is done when its output file exists. Every output is written to a temporary file in the same folder and
renamed into place (``os.replace`` is atomic on POSIX), so a task killed midway leaves no half-written output and
the next run does it again; finished tasks are skipped. Tasks run as soon as the tasks they depend on are done,
in a pool of worker processes (``spawn``: no inherited threads), each with one torch thread; or on any executor
with ``submit`` and ``shutdown`` (:class:`ula.experiments.ray_pool.RayExecutor`: Ray tasks, on one machine or a
cluster).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

from ula.processes import worker_init

T = TypeVar("T")

CACHED, DONE, FAILED, BLOCKED = "cached", "done", "failed", "blocked"


def default_jobs() -> int:
    """Worker processes: one per core."""
    return max(1, os.cpu_count() or 1)


@dataclass
class Outcome:
    """What happened to one task in a run."""

    status: str
    """cached (output existed), done, failed, or blocked (a dependency failed)."""
    seconds: float = 0.0
    """Wall time of the task in this run."""
    error: str = ""
    """The error, for failed and blocked tasks."""


def _timed(work: Callable[[Any], None], task: Any) -> float:
    start = time.time()
    work(task)
    return time.time() - start


@dataclass
class TaskGraph(Generic[T]):
    """Tasks by key, with their dependencies (keys), their output files and the function that does one."""

    tasks: Mapping[str, T]
    deps: Callable[[T], list[str]]
    output: Callable[[T], Path]
    work: Callable[[T], None]
    """Does one task; must be picklable (a module-level function or a functools.partial of one) for jobs > 1."""

    def run(self, jobs: int | None = None, log: Callable[[str], None] = print, executor: Executor | None = None
            ) -> dict[str, Outcome]:
        """Run every task not done yet, each after its dependencies; returns the outcome of every task.

        Args:
            jobs: tasks at a time (None: one per core); 1 without an executor runs the tasks in this process, in
                order.
            log: receives one line per finished task.
            executor: where the tasks run (None: a pool of ``jobs`` worker processes); shut down at the end.
        """
        jobs = jobs or default_jobs()
        outcomes: dict[str, Outcome] = {k: Outcome(CACHED) for k, t in self.tasks.items() if self.output(t).exists()}
        todo = [k for k in self.tasks if k not in outcomes]
        total = len(todo)

        def finish(key: str, outcome: Outcome) -> None:
            outcomes[key] = outcome
            n = sum(1 for k in todo if k in outcomes)
            if outcome.status == DONE:
                log(f"[{n}/{total}] {key}: {outcome.seconds:.1f} s")
            else:
                log(f"[{n}/{total}] {key}: {outcome.status}: {outcome.error}")

        def ready() -> list[str]:
            out = []
            for key in todo:
                if key in outcomes or key in running.values():
                    continue
                states = [outcomes.get(d) for d in self.deps(self.tasks[key])]
                bad = [d for d, o in zip(self.deps(self.tasks[key]), states) if o and o.status in (FAILED, BLOCKED)]
                if bad:
                    finish(key, Outcome(BLOCKED, error=f"needs {', '.join(bad)}"))
                elif all(o is not None for o in states):
                    out.append(key)
            return out

        running: dict[Future, str] = {}
        if jobs == 1 and executor is None:
            while batch := ready():
                for key in batch:
                    try:
                        finish(key, Outcome(DONE, _timed(self.work, self.tasks[key])))
                    except Exception as exc:  # noqa: BLE001 - any task error: record it, go on with the others
                        finish(key, Outcome(FAILED, error=f"{type(exc).__name__}: {exc}"))
            return outcomes
        import multiprocessing

        pool = executor or ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                                               initializer=worker_init)
        try:
            while True:
                for key in ready():
                    if len(running) >= jobs * 2:
                        break
                    running[pool.submit(_timed, self.work, self.tasks[key])] = key
                if not running:
                    break
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    key = running.pop(fut)
                    try:
                        finish(key, Outcome(DONE, fut.result()))
                    except Exception as exc:  # noqa: BLE001 - a worker's error, or a crashed worker
                        finish(key, Outcome(FAILED, error=f"{type(exc).__name__}: {exc}"))
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return outcomes
