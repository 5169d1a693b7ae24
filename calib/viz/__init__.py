"""Visualization: Rerun recordings of a run (calib/viz/rerun.py is the only module that imports rerun).

``make_recorder(path | None)`` gives a ``RerunRecorder`` writing ``path`` or, for ``None``, a
``NullRecorder`` whose methods do nothing, so the pipeline never asks whether viewing is on (style.md #8).
Importing this package does not import rerun.
"""

from calib.viz.recorder import NullRecorder, Recorder, make_recorder, view_run

__all__ = ["NullRecorder", "Recorder", "make_recorder", "view_run"]
