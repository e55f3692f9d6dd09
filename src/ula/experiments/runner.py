"""Running a graph of tasks once each: on-disk caching, atomic outputs, a pool of workers.

Whether a task is done is the graph's ``done`` callable's to say (``ula reproduce``: its output's provenance stamp
matches, :func:`ula.experiments.cells.staleness`); it is asked once per task, before anything runs. Every output is
written to a temporary file in the same folder and renamed into place (``os.replace`` is atomic on POSIX), so a
task killed midway leaves no half-written output and the next run does it again. A task that is not done runs
when something still needs it: it is a task no other task reads (a goal, such as a cell), or a task that reads it
runs; one that only done tasks read is *skipped* (their outputs already hold what it would give them). Tasks run
as soon as the tasks they depend on are done, in a pool of worker processes (``spawn``: no inherited threads),
each with one torch thread; or on any executor with ``submit`` and ``shutdown``
(:class:`ula.experiments.ray_pool.RayExecutor`: Ray tasks, on one machine or a cluster).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from ula.processes import worker_init
from ula.provenance import CpuShare

T = TypeVar("T")

CACHED, DONE, FAILED, BLOCKED, SKIPPED = "cached", "done", "failed", "blocked", "skipped"


def default_jobs() -> int:
    """Worker processes: one per core."""
    return max(1, os.cpu_count() or 1)


@dataclass
class Outcome:
    """What happened to one task in a run."""

    status: str
    """cached (done before this run), done (computed now), failed, blocked (a dependency failed) or skipped (not
    done, but only done tasks read it)."""
    seconds: float = 0.0
    """Wall time of the task in this run."""
    error: str = ""
    """The error, for failed and blocked tasks."""
    started: float = 0.0
    """When the task started (seconds since the epoch, on the clock of the process that ran it)."""
    cpu_s: float = 0.0
    """CPU seconds of the process that ran the task, during it (:class:`ula.provenance.CpuShare`)."""
    other_cpu_s: float | None = None
    """CPU seconds every other process of that machine used meanwhile (other workers included); None where the
    machine does not say."""


def _timed(work: Callable[[Any], None], task: Any) -> dict[str, Any]:
    start, cpu = time.time(), CpuShare()
    work(task)
    used = cpu.read()
    return {"seconds": time.time() - start, "started": start, "cpu_s": used["this_run"],
            "other_cpu_s": used["other_processes"]}


@dataclass
class TaskGraph(Generic[T]):
    """Tasks by key, with their dependencies (keys), the rule that says which are done, and the function that does
    one."""

    tasks: Mapping[str, T]
    deps: Callable[[T], list[str]]
    done: Callable[[T], bool]
    """Whether a task is done (its output may be used as it is); asked once per task, in the calling process."""
    work: Callable[[T], None]
    """Does one task; must be picklable (a module-level function or a functools.partial of one) for jobs > 1."""

    def needed(self) -> tuple[dict[str, bool], list[str]]:
        """Whether each task is done, and the keys of the tasks to run (in the graph's order): every task that is
        not done and that no task reads, and every task that is not done and that a task to run reads."""
        done = {k: bool(self.done(t)) for k, t in self.tasks.items()}
        read = {d for t in self.tasks.values() for d in self.deps(t)}
        todo = [k for k in self.tasks if not done[k] and k not in read]
        wanted = set(todo)
        while todo:
            for d in self.deps(self.tasks[todo.pop()]):
                if d in self.tasks and not done[d] and d not in wanted:
                    wanted.add(d)
                    todo.append(d)
        return done, [k for k in self.tasks if k in wanted]

    def run(self, jobs: int | None = None, log: Callable[[str], None] = print, executor: Executor | None = None,
            record: Callable[[str, Outcome], None] | None = None) -> dict[str, Outcome]:
        """Run every task that is not done and is needed (:meth:`needed`), each after its dependencies; returns
        the outcome of every task.

        Args:
            jobs: tasks at a time (None: one per core); 1 without an executor runs the tasks in this process, in
                order.
            log: receives one line per finished task.
            executor: where the tasks run (None: a pool of ``jobs`` worker processes); shut down at the end.
            record: called in this process with each finished task's key and outcome, as it finishes.
        """
        jobs = jobs or default_jobs()
        done, todo = self.needed()
        outcomes: dict[str, Outcome] = {k: Outcome(CACHED if done[k] else SKIPPED) for k in self.tasks
                                        if k not in todo}
        total = len(todo)

        def finish(key: str, outcome: Outcome) -> None:
            outcomes[key] = outcome
            if record is not None:
                record(key, outcome)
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
                        finish(key, Outcome(DONE, **_timed(self.work, self.tasks[key])))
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
                        finish(key, Outcome(DONE, **fut.result()))
                    except Exception as exc:  # noqa: BLE001 - a worker's error, or a crashed worker
                        finish(key, Outcome(FAILED, error=f"{type(exc).__name__}: {exc}"))
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return outcomes
