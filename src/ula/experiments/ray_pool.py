"""Tasks of the reproduction as Ray tasks, on a local Ray instance or on a cluster (the optional extra ``.[ray]``).

:class:`RayExecutor` is a :class:`concurrent.futures.Executor`, so :class:`ula.experiments.runner.TaskGraph` runs
the same graph on it as on its process pool, with the same on-disk caching: a task is done when its output's
stamp matches (``ula.experiments.cells.staleness``), every output is written atomically, and the driver decides
what to run from the files. On a cluster the
output directory must be on storage every node sees (the same path everywhere), and every node needs ula
installed. A worker process that dies (killed, out of memory, a lost node) makes Ray run its task again, up to
:data:`RETRIES` times; the task starts over from its outputs on disk (pre-training from its last checkpoint).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from concurrent.futures import Executor, Future
from typing import Any

from ula.errors import MissingExtraError

RETRIES = 3
"""Times Ray runs a task again after its worker process died."""
LOCAL_OBJECT_STORE = 100 * 2**20
"""Object store of a local instance, bytes: tasks pass only small values, their outputs go to disk."""


def _ray():
    try:
        import ray
    except ImportError:
        raise MissingExtraError("--ray needs Ray: pip install -e \".[ray]\"") from None
    return ray


def _in_worker(fn: Callable[..., Any], *args: Any) -> Any:
    """Run ``fn`` in a Ray worker with one torch thread, as the process pool's workers do."""
    import torch

    torch.set_num_threads(1)
    return fn(*args)


class RayExecutor(Executor):
    """Runs each submitted call as a Ray task needing one CPU.

    Args:
        address: a running cluster's address ("auto": the one this machine belongs to); None starts a local
            instance with ``cpus`` CPUs, stopped again by :meth:`shutdown`.
        cpus: CPUs of a local instance (None: every core).
    """

    def __init__(self, address: str | None = None, cpus: int | None = None) -> None:
        ray = _ray()
        self._ray = ray
        self._owner = not ray.is_initialized()
        if self._owner:
            local = address is None
            ray.init(address=address, num_cpus=cpus if local else None, include_dashboard=False,
                     object_store_memory=LOCAL_OBJECT_STORE if local else None, logging_level=logging.WARNING,
                     configure_logging=True)
        self._task = ray.remote(num_cpus=1, max_retries=RETRIES)(_in_worker)
        self._refs: list[Any] = []

    @property
    def cpus(self) -> int:
        """CPUs of the instance or cluster: the tasks that can run at once."""
        return max(1, int(self._ray.cluster_resources().get("CPU", 1)))

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        if kwargs:
            raise TypeError("RayExecutor.submit takes positional arguments only")
        ref = self._task.remote(fn, *args)
        self._refs.append(ref)
        future: Future = Future()

        def settle(done: Future) -> None:  # a task's own error, not Ray's wrapper with the remote traceback
            exc = done.exception()
            if exc is None:
                future.set_result(done.result())
            else:
                future.set_exception(getattr(exc, "cause", None) or exc)

        ref.future().add_done_callback(settle)
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if cancel_futures:
            for ref in self._refs:
                with contextlib.suppress(Exception):  # a task that has finished cannot be cancelled
                    self._ray.cancel(ref, force=True)
        self._refs.clear()
        if self._owner and self._ray.is_initialized():
            self._ray.shutdown()
