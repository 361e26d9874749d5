"""Progress of long work: a tqdm bar on a terminal, progress lines in the log elsewhere.

``dexgen generate``, ``dexgen meshes``, ``gqcnn train`` and ``gqcnn evaluate`` run for minutes
to hours, often in the background or on a cluster with their output in a file, where a tqdm bar
would be silent (``disable=None`` hides it off a terminal) or a wall of carriage returns.
:func:`progress_bar` gives the bar when standard error is a terminal and otherwise a
:class:`LogProgress`, which logs ``desc: n/total (pct) rate, eta, postfix`` at INFO every
``interval_s`` seconds (and at the end); both have ``update``, ``set_postfix`` and ``close``.
"""

from __future__ import annotations

import logging
import sys
import time

log = logging.getLogger("progress")

#: Seconds between two progress lines in a log.
LOG_INTERVAL_S = 30.0


class LogProgress:
    """Progress as log lines (see the module docstring)."""

    def __init__(self, total: int, desc: str, unit: str, interval_s: float = LOG_INTERVAL_S):
        self.total, self.desc, self.unit, self.interval_s = total, desc, unit, interval_s
        self.n, self.postfix = 0, ""
        self.t0 = self.last = time.perf_counter()
        self.closed = False

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.perf_counter()
        if now - self.last >= self.interval_s:
            self.last = now
            self._log(now)

    def set_postfix(self, **values) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._log(time.perf_counter())

    def _log(self, now: float) -> None:
        elapsed = max(now - self.t0, 1e-9)
        rate = self.n / elapsed
        share = f" ({self.n / self.total:.0%})" if self.total else ""
        eta = (f", eta {(self.total - self.n) / rate:.0f} s"
               if self.total and rate > 0 and self.n < self.total else "")
        extra = f", {self.postfix}" if self.postfix else ""
        # slow work (a few objects a minute) as seconds per item rather than "0.0 obj/s"
        speed = (f"{rate:.1f} {self.unit}/s" if rate >= 1 or self.n == 0
                 else f"{1 / rate:.1f} s/{self.unit}")
        log.info("%s: %d/%d %s%s in %.0f s, %s%s%s", self.desc, self.n, self.total,
                 self.unit, share, elapsed, speed, eta, extra)

    def __enter__(self) -> LogProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def progress_bar(total: int, desc: str, unit: str, leave: bool = True,
                 interval_s: float = LOG_INTERVAL_S):
    """A tqdm bar when standard error is a terminal, else a :class:`LogProgress`."""
    if sys.stderr.isatty():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, leave=leave)
    return LogProgress(total, desc, unit, interval_s)
