"""calibration.yaml (canonical) and the vehicle-stack export formats. Torch-, open3d- and rerun-free.

``export_calibration(calib_path, fmt, out_path=None, **options) -> str`` is what ``calib export`` calls;
``format_names()`` lists the formats, ``get_format(name).options`` their options.
"""

from calib.export.atomic import atomic_write_bytes, atomic_write_text
from calib.export.canonical import CalibrationResult, read_calibration, write_calibration
from calib.export.registry import FORMATS, ReadBack, export_calibration, format_names, get_format, read_export

__all__ = [
    "FORMATS",
    "CalibrationResult",
    "ReadBack",
    "atomic_write_bytes",
    "atomic_write_text",
    "export_calibration",
    "format_names",
    "get_format",
    "read_calibration",
    "read_export",
    "write_calibration",
]
