"""One thread for numpy's and scipy's OpenBLAS and for OpenCV: calib parallelises over processes.

calib's BLAS calls are point clouds times 3x3 rotations: memory-bound, no faster on two threads, and
with worker processes (calib.frame_workers, calib.refine.solve_all) or anything else running, OpenBLAS'
threads wait on each other: a (112000, 3) @ (3, 3) product took 4-21 ms with two threads on a busy
2-core machine and 2.2 ms with one. The wheels' OpenBLAS builds are found in their own library folders
and set through their exported setters (what threadpoolctl does), so it works after numpy is imported.
OpenCV's pool is set to one thread in the parent, before any fork: a forked worker that touches the
pool it inherited (cv2.setNumThreads there) waits forever on the parent's sleeping threads.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
            "openblas_set_num_threads")


@functools.cache
def one_thread_libraries() -> int:
    """Set every bundled OpenBLAS (and OpenCV) to one thread; returns how many BLAS libraries were set."""
    import cv2
    import numpy
    import scipy

    cv2.setNumThreads(1)

    done = 0
    for package in (numpy, scipy):
        folder = Path(package.__file__).parent.parent / f"{package.__name__}.libs"
        for lib in sorted(folder.glob("libscipy_openblas*.so")):
            try:
                handle = ctypes.CDLL(str(lib))
            except OSError:
                continue
            for name in _SETTERS:
                setter = getattr(handle, name, None)
                if setter is not None:
                    setter(ctypes.c_int(1))
                    done += 1
                    break
    return done
