"""Import open3d on machines without a system libusb-1.0, without its plotly viewer until it is used.

open3d's pybind module links against libusb-1.0.so.0. The ``libusb-package`` wheel ships that library;
loading it with RTLD_GLOBAL first lets open3d resolve the symbol without any apt step.

``import open3d`` also imports its plotly viewer (``open3d.visualization.draw_plotly``, which loads dash and
plotly): 0.29 of a 0.54 s import, paid by every stage-2 worker while the run waits for their first scan
registrations. calib never draws with it. A stand-in module takes its place during the import; its three
functions load the real one on first call and hand over to it, so other code in the process loses nothing.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import sys
import types

_VIEWER = "open3d.visualization.draw_plotly"
_VIEWER_FUNCTIONS = ("get_plotly_fig", "draw_plotly", "draw_plotly_server")  # what open3d.visualization imports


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
    if "open3d" not in sys.modules and _VIEWER not in sys.modules:
        sys.modules[_VIEWER] = _deferred_viewer()
    import open3d as o3d

    return o3d


def _deferred_viewer() -> types.ModuleType:
    """The stand-in for open3d's plotly viewer module: each function imports the real module (dash, plotly)
    when first called and calls its namesake."""
    stand_in = types.ModuleType(_VIEWER, "open3d's plotly viewer, imported on first use (calib._open3d)")

    def real() -> types.ModuleType:
        if sys.modules.get(_VIEWER) is stand_in:
            del sys.modules[_VIEWER]
        module = importlib.import_module(_VIEWER)  # (which binds the package's draw_plotly to the module)
        for name in _VIEWER_FUNCTIONS:  # the package's names as open3d's own import binds them
            setattr(sys.modules["open3d.visualization"], name, getattr(module, name))
        return module

    def forward(name: str):
        def call(*args, **kwargs):
            return getattr(real(), name)(*args, **kwargs)

        call.__name__ = call.__qualname__ = name
        return call

    for name in _VIEWER_FUNCTIONS:
        setattr(stand_in, name, forward(name))
    return stand_in
