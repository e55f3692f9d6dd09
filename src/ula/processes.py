"""Worker processes that never outlive the run that started them.

:func:`worker_init` is the initializer of every pool ula starts (the ablation's worker, the evaluation's and
``ula reproduce``'s). Ctrl-C belongs to the parent, which stops its pools; and on Linux the kernel kills a worker
when its parent dies, by ``kill -9`` too, which no handler sees, so a killed run leaves nothing writing into its
directory while the rerun takes it up.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading

_PR_SET_PDEATHSIG = 1


def available_cores() -> int:
    """CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def worker_init() -> None:
    """Set up a worker process: ignore Ctrl-C, die with the parent (Linux), one torch thread."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        parent = multiprocessing.parent_process()
        if parent is not None and os.getppid() != parent.pid:  # the parent died before the request was made
            os._exit(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch
    from tqdm import tqdm

    # tqdm's default lock holds a multiprocessing semaphore, which a worker stopped by its pool cannot release: the
    # resource tracker would then warn about it on stderr after the run's last line. A worker's bars need no
    # cross-process lock.
    tqdm.set_lock(threading.RLock())

    torch.set_num_threads(1)  # small networks: threads only contend with the other workers
