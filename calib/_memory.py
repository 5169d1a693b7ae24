"""Hand a finished run's memory back to the operating system."""

from __future__ import annotations

import ctypes
import ctypes.util


def return_freed_memory() -> None:
    """Hand the heap's free pages back to the OS (glibc; elsewhere nothing). A run's arrays are freed when
    it ends, but glibc keeps most of that memory for reuse, fragmented: three 30-frame runs in one process
    held 1157 MB, 435 MB after malloc_trim. With --camera all (one run per camera) it would pile up."""
    try:
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
