"""Import open3d on machines without a system libusb-1.0.

open3d's pybind module links against libusb-1.0.so.0. The ``libusb-package`` wheel ships that library;
loading it with RTLD_GLOBAL first lets open3d resolve the symbol without any apt step.
"""

from __future__ import annotations

import ctypes
import functools


@functools.cache
def open3d():
    """Return the open3d module, preloading the wheel's libusb when the system has none."""
    try:
        import libusb_package

        path = libusb_package.get_library_path()
        if path is not None:
            ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    except (ImportError, OSError):  # a system libusb may still be there
        pass
    import open3d as o3d

    return o3d
