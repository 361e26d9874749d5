"""Process-wide state shared by planning threads (gqcnn.process_state)."""

import threading
import time

import numpy as np  # noqa: F401 - loads the BLAS that the limit applies to
from threadpoolctl import threadpool_info

from gqcnn import process_state
from gqcnn.process_state import one_blas_thread


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_one_blas_thread_on_many_threads_restores_the_limit_once_all_have_left(monkeypatch):
    # a fresh scan of the loaded libraries (earlier tests may have loaded more BLAS copies)
    monkeypatch.setattr(process_state, "_THREADPOOLS", None)
    before = _blas_threads()
    assert before, "numpy's BLAS is not loaded"
    inside: list[int] = []
    start = threading.Barrier(4)

    def work() -> None:
        start.wait()
        for _ in range(50):
            with one_blas_thread():
                time.sleep(0.001)  # lets the others in and out meanwhile (the plan's work)
                inside.append(process_state._BLAS_USERS)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # the threads overlapped, and once all have left the process has its own limit back (with
    # threadpoolctl's own context on each thread, one run of this left the process at 1)
    assert len(inside) == 200 and max(inside) > 1
    assert process_state._BLAS_USERS == 0 and _blas_threads() == before
    with one_blas_thread():
        assert _blas_threads() == [1] * len(before)
