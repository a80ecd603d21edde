"""Memory for big short-lived tensors: glibc's malloc keeps what a training or evaluation step
freed for the next step instead of giving it back to the system.

glibc serves allocations above its mmap threshold (at most 32 MiB) with fresh pages and
unmaps them when freed, so every batch's large tensors (a batch of 256 rasters as float32
is 113 MB) are page-faulted in again, 4 KiB at a time; on this virtual machine that was a
quarter of SAPI's evaluation time. `keep_freed_memory()` turns mmap off for the process
(`M_MMAP_MAX = 0`) and raises the trim threshold to 1 GiB, so freed blocks are reused. The
numbers are untouched (the same operations on the same values); the process keeps up to
1 GiB more than it uses at the moment. A no-op where glibc is not the C library.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4  # glibc's mallopt parameters (malloc.h)
KEEP_BYTES = 1 << 30
_done: list[bool] = []


def keep_freed_memory() -> bool:
    """Tune glibc's malloc for this process (once); True when it took effect."""
    if _done:
        return _done[0]
    ok = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            ok = bool(libc.mallopt(_M_MMAP_MAX, 0)) and bool(
                libc.mallopt(_M_TRIM_THRESHOLD, KEEP_BYTES)
            )
        except (OSError, AttributeError):  # not glibc
            ok = False
    _done.append(ok)
    return ok


__all__ = ["KEEP_BYTES", "keep_freed_memory"]
