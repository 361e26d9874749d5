"""Process-wide CPU settings that the GQ-CNN's kernels need to run at full speed.

* Subnormal floats make CPU kernels up to 100x slower once gradients or activations get tiny:
  flush them to zero.
* glibc hands every allocation above its mmap threshold (a few MB, adapted at run time) to
  ``mmap`` and returns it on ``free``, so every fresh activation tensor of a training step costs
  a page fault per 4 KB page on first touch (~3 ms per 8 MB tensor on this machine's VM, a
  ~15 % slower paper-network step). Raising the mmap and trim thresholds keeps freed blocks in
  the heap for the next step. Only on Linux with glibc; elsewhere a no-op.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys

import torch

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_KEEP_BYTES = 1 << 30
_done = False


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds to 1 GiB; True where that took effect."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        ok = bool(libc.mallopt(_M_MMAP_THRESHOLD, _KEEP_BYTES)) and \
            bool(libc.mallopt(_M_TRIM_THRESHOLD, _KEEP_BYTES))
    except (OSError, AttributeError):
        return False
    if not ok:
        log.debug("mallopt refused the thresholds: freed tensors go back to the kernel")
    return ok


def tune_cpu() -> None:
    """Flush subnormals to zero and keep freed tensor memory in the heap (idempotent)."""
    global _done
    torch.set_flush_denormal(True)
    if not _done:
        keep_freed_memory()
        _done = True
