"""Worker processes that end with their parent.

A process pool's workers outlive a parent killed with ``kill -9`` (or by the out-of-memory
killer): they keep computing, and hold memory, until their next task. :func:`process_pool`
makes the pool every parallel command uses; each worker asks the Linux kernel
(``prctl(PR_SET_PDEATHSIG, SIGTERM)``) to be terminated when its parent dies, and checks that the
parent is still there at the moment it starts (the race the request leaves open).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor

PR_SET_PDEATHSIG = 1


def end_with_parent(parent: int) -> None:
    """Pool initializer: terminate this worker when ``parent`` (a pid) dies (Linux only; a
    no-op elsewhere)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):
            return
    if os.getppid() != parent:  # the parent died before the request was made
        os._exit(1)


def _start(parent: int, initializer, initargs: tuple) -> None:
    end_with_parent(parent)
    if initializer is not None:
        initializer(*initargs)


def process_pool(workers: int, initializer=None, initargs: tuple = ()) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` processes that end with this one, each running
    ``initializer(*initargs)`` first when given."""
    return ProcessPoolExecutor(max_workers=workers, initializer=_start,
                               initargs=(os.getpid(), initializer, initargs))
