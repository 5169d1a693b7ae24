"""numba's njit with its on-disk cache where one can be written.

The compiled kernels (calib/refine_kernel.py, calib/geometry/visibility.py) take ~3 s to compile once;
numba caches them beside the module or in the user's cache folder. Where neither is writable (a
read-only install, no HOME), numba refuses to cache at decoration time: compile in memory instead.

A cached kernel is recompiled when its own file changes, not when a compiled helper it calls from another
file does (numba's cache looks at the kernel's file only: numba/numba#9563). refine_kernel's culling calls
geometry.visibility's z-buffer helpers: after editing those, delete calib/__pycache__/refine_kernel.*.nb[ic].
"""

from __future__ import annotations

from numba import njit


def compiled(fn):
    """``njit(cache=True, nogil=True)``, or the same without the disk cache where none can be written."""
    try:
        return njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return njit(cache=False, nogil=True)(fn)
