"""KITTI raw ``calib_velo_to_cam.txt`` (formats.md §5): R and T map LiDAR (velo) points into the camera,
i.e. T_cam_lidar, row-major, space separated. We also append the object/odometry-style
``Tr_velo_to_cam`` line (3x4 [R|T]) so both kinds of KITTI readers find what they look for.
"""

from __future__ import annotations

import datetime as _dt

import numpy as np

from calib.errors import InputError
from calib.export.canonical import CalibrationResult
from calib.export.registry import Format, ReadBack, register
from calib.geometry import se3

_MONTHS = ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec")


def _calib_time(created: str) -> str:
    """'2026-12-14T12:00:00Z' -> '14-Dec-2026 12:00:00' (KITTI's format; English months, no locale)."""
    try:
        t = _dt.datetime.strptime(created[:19], "%Y-%m-%dT%H:%M:%S")
    except ValueError:
        t = _dt.datetime.now(_dt.UTC)
    return f"{t.day:02d}-{_MONTHS[t.month - 1]}-{t.year} {t:%H:%M:%S}"


def _row(values: np.ndarray) -> str:
    # KITTI prints %e with 6 decimals; 9 keeps the rotation orthonormal to 1e-9 after a round trip.
    return " ".join(f"{v:.9e}" for v in np.asarray(values, dtype=np.float64).reshape(-1))


def write_kitti(result: CalibrationResult, **_: object) -> str:
    """calib_velo_to_cam.txt text for ``result.T_cam_lidar`` (velo -> this camera, unrectified)."""
    T = result.T_cam_lidar
    return "\n".join([
        f"calib_time: {_calib_time(str(result.created))}",
        f"R: {_row(T[:3, :3])}",
        f"T: {_row(T[:3, 3])}",
        "delta_f: 0.000000e+00 0.000000e+00",
        "delta_c: 0.000000e+00 0.000000e+00",
        f"Tr_velo_to_cam: {_row(T[:3, :4])}",
        "",
    ])


def parse_kitti_calib(text: str) -> dict[str, str]:
    """``key: value`` lines; split on the FIRST colon only, because calib_time's value has colons."""
    out: dict[str, str] = {}
    for line in text.splitlines():
        if ":" not in line:
            continue
        key, value = line.split(":", 1)
        out[key.strip()] = value.strip()
    return out


def _numbers(fields: dict[str, str], key: str, n: int) -> np.ndarray:
    if key not in fields:
        raise InputError(f"KITTI calibration: no {key}: line")
    try:
        a = np.array([float(v) for v in fields[key].split()])
    except ValueError:
        raise InputError(f"KITTI calibration: {key} must be numbers") from None
    if a.size != n:
        raise InputError(f"KITTI calibration: {key} needs {n} numbers, got {a.size}")
    return a


def read_kitti(text: str, **_: object) -> ReadBack:
    """R/T (raw) or Tr_velo_to_cam (object/odometry) -> T_cam_lidar; the printed R is re-orthonormalized."""
    fields = parse_kitti_calib(text)
    if "R" in fields and "T" in fields:
        R = _numbers(fields, "R", 9).reshape(3, 3)
        t = _numbers(fields, "T", 3)
    else:
        key = "Tr_velo_to_cam" if "Tr_velo_to_cam" in fields else "Tr"
        M = _numbers(fields, key, 12).reshape(3, 4)
        R, t = M[:, :3], M[:, 3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-4:
        raise InputError("KITTI calibration: R is not a rotation matrix")
    return ReadBack(se3.make_T(se3.nearest_rotation(R), t), "velo", "cam")


register(Format("kitti", "KITTI raw calib_velo_to_cam.txt (R, T = T_cam_velo) plus a Tr_velo_to_cam line",
                "calib_velo_to_cam.txt", write_kitti, read_kitti, {}))
