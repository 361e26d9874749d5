"""Process-wide state that planning threads share (``gqcnn serve --concurrency N`` plans on
several threads of one process): BLAS thread limits belong to the process, not to a thread, so
changes to them are counted here."""

from __future__ import annotations

import contextlib
import threading

from threadpoolctl import ThreadpoolController

_THREADPOOLS: ThreadpoolController | None = None
# BLAS limits are process-wide: plans on several threads (``gqcnn serve --concurrency N``)
# share one limit, set by the first to enter and restored by the last to leave.
_BLAS_LOCK = threading.Lock()
_BLAS_USERS = 0
_BLAS_LIMITER = None


@contextlib.contextmanager
def one_blas_thread():
    """A context with BLAS on one thread (the library scan is done once, it costs ~5 ms);
    thread-safe."""
    global _THREADPOOLS, _BLAS_USERS, _BLAS_LIMITER
    with _BLAS_LOCK:
        if _THREADPOOLS is None:
            _THREADPOOLS = ThreadpoolController()
        if _BLAS_USERS == 0:
            _BLAS_LIMITER = _THREADPOOLS.limit(limits=1, user_api="blas")
        _BLAS_USERS += 1
    try:
        yield
    finally:
        with _BLAS_LOCK:
            _BLAS_USERS -= 1
            if _BLAS_USERS == 0:
                _BLAS_LIMITER.restore_original_limits()
                _BLAS_LIMITER = None
