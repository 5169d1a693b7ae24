"""The export format registry and ``export_calibration`` (what ``calib export`` calls).

Every format is generated from the canonical calibration.yaml (design.md) and nothing else. Each entry
has a writer ``(result, **options) -> text`` and, where the format can be read back, a reader
``(text, **options) -> ReadBack`` that recovers T_cam_lidar (LiDAR -> camera optical), so a test (or a
user) can check the round trip. Torch-, open3d- and rerun-free: this path must answer in well under a
second; cv2 is imported only by the opencv format.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.export.atomic import atomic_write_text
from calib.export.canonical import (
    CalibrationResult,
    calibration_from_dict,
    dump_calibration_json,
    dump_calibration_yaml,
    read_calibration,
)
from calib.types import CameraModel


@dataclass
class ReadBack:
    """What a format's reader recovers. T_cam_lidar: (4, 4) LiDAR -> camera optical frame (converted back
    from the format's own convention); frames as written; camera where the format carries intrinsics."""

    T_cam_lidar: np.ndarray
    parent_frame: str = ""
    child_frame: str = ""
    camera: CameraModel | None = None


@dataclass(frozen=True)
class Format:
    """One export format. ``options`` maps each accepted option name to a one-line help text."""

    name: str
    summary: str
    default_filename: str
    write: Callable[..., str]
    read: Callable[..., ReadBack] | None = None
    options: dict[str, str] = field(default_factory=dict)


FORMATS: dict[str, Format] = {}


def register(fmt: Format) -> Format:
    FORMATS[fmt.name] = fmt
    return fmt


def get_format(name: str) -> Format:
    """The registered format called ``name``; InputError listing the known ones otherwise."""
    _load_all()
    key = name.strip().lower()
    if key not in FORMATS:
        raise InputError(f"unknown export format {name!r}: use one of {', '.join(sorted(FORMATS))}")
    return FORMATS[key]


def format_names() -> list[str]:
    _load_all()
    return sorted(FORMATS)


def check_options(fmt: Format, options: dict[str, object]) -> None:
    unknown = sorted(set(options) - set(fmt.options))
    if unknown:
        allowed = ", ".join(sorted(fmt.options)) or "none"
        raise InputError(f"format {fmt.name!r} has no option {unknown[0]!r}: its options are {allowed}")


def export_text(result: CalibrationResult, fmt: str, **options: object) -> str:
    """The text of ``result`` in format ``fmt`` (options as strings or values, unknown ones refused)."""
    f = get_format(fmt)
    options = {k: v for k, v in options.items() if v is not None}
    check_options(f, options)
    return f.write(result, **options)


def export_calibration(calib_path: str | os.PathLike, fmt: str, out_path: str | os.PathLike | None = None,
                       **options: object) -> str:
    """Read and validate ``calib_path`` (calibration.yaml), convert it to ``fmt`` and return the text.

    With ``out_path`` the text is also written there atomically. Raises InputError for a bad calibration
    file, an unknown format or option; OutputError when ``out_path`` cannot be written.
    """
    result = read_calibration(calib_path)
    text = export_text(result, fmt, **options)
    if out_path is not None:
        atomic_write_text(out_path, text)
    return text


def read_export(fmt: str, text: str, **options: object) -> ReadBack:
    """Parse text written in ``fmt`` back into T_cam_lidar; InputError when the format cannot be read back."""
    f = get_format(fmt)
    if f.read is None:
        raise InputError(f"format {fmt!r} cannot be read back")
    return f.read(text, **{k: v for k, v in options.items() if v is not None})


# ----------------------------------------------------------------------------------- shared helpers


def num(x: float, digits: int = 10) -> str:
    """Compact float text with ``digits`` significant digits and no negative zero."""
    x = float(x)
    if not math.isfinite(x):
        raise InputError(f"cannot export a non-finite value ({x}); the calibration file is damaged")
    s = format(x, f".{digits}g")
    return "0" if s in ("-0", "0") else s


def opt_str(options: dict, key: str, default: str) -> str:
    v = options.get(key)
    return default if v is None or v == "" else str(v)


def opt_choice(options: dict, key: str, default: str, choices: tuple[str, ...]) -> str:
    v = opt_str(options, key, default).lower()
    if v not in choices:
        raise InputError(f"option {key}={v!r} is not valid: use one of {', '.join(choices)}")
    return v


def opt_pose6(options: dict, key: str) -> np.ndarray | None:
    """Option given as 'x,y,z,roll,pitch,yaw' (m, rad, URDF rpy) or a 4x4; returns a 4x4 or None."""
    from calib.geometry import se3

    v = options.get(key)
    if v is None:
        return None
    if isinstance(v, str):
        try:
            vals = [float(s) for s in v.replace(",", " ").split()]
        except ValueError:
            raise InputError(f"option {key}={v!r}: give 'x,y,z,roll,pitch,yaw' in metres and radians") from None
        v = vals
    a = np.asarray(v, dtype=np.float64)
    if a.shape == (4, 4):
        return se3.check_rigid(a, key)
    if a.shape != (6,):
        raise InputError(f"option {key}: give 'x,y,z,roll,pitch,yaw' in metres and radians")
    return se3.make_T(se3.R_from_rpy(*a[3:]), a[:3])


def camera_frame(result: CalibrationResult) -> str:
    return result.camera_frame_id or "camera_optical_frame"


def lidar_frame(result: CalibrationResult) -> str:
    return result.lidar_frame_id or "lidar"


# ----------------------------------------------------------------------------------- canonical formats


def _read_canonical(text: str, **_: object) -> ReadBack:
    import yaml

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise InputError(f"not valid YAML/JSON: {err}") from err
    r = calibration_from_dict(data, source="export")
    return ReadBack(r.T_cam_lidar, r.lidar_frame_id, r.camera_frame_id, r.camera)


register(Format("yaml", "canonical calibration.yaml (design.md), version 1", "calibration.yaml",
                lambda r, **o: dump_calibration_yaml(r), _read_canonical))
register(Format("json", "canonical calibration as JSON (same keys; unmeasured values are null)",
                "calibration.json", lambda r, **o: dump_calibration_json(r), _read_canonical))


_LOADED = False


def _load_all() -> None:
    """Import the format modules (each registers itself). Lazy so that importing the registry is cheap."""
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    from calib.export import kitti, opencv_fs, ros, stacks  # noqa: F401


def default_filename(fmt: str) -> Path:
    return Path(get_format(fmt).default_filename)
