"""The user's prior (`calib run --init`): a calibration.yaml, the log's tf_static, or six numbers.

Six numbers ``"x y z roll pitch yaw"`` (metres, degrees) are the camera optical frame's pose in the LiDAR
frame, the way a URDF joint or `static_transform_publisher` with parent = LiDAR, child = camera optical
frame is written (R = Rz(yaw) Ry(pitch) Rx(roll)). A forward-looking camera at the LiDAR origin is
``"0 0 0 -90 0 -90"``. The returned prior is always ``T_cam_lidar``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.errors import GeometryError, InputError
from calib.geometry.se3 import R_from_rpy, check_rigid, invert, make_T


def prior_from_numbers(text: str) -> np.ndarray:
    """Parse ``"x y z roll pitch yaw"`` (m, deg; camera pose in the LiDAR frame) -> T_cam_lidar."""
    parts = text.replace(",", " ").split()
    try:
        values = [float(p) for p in parts]
    except ValueError as err:
        raise InputError(f"--init {text!r}: not numbers; give 'x y z roll pitch yaw' in m and deg") from err
    if len(values) != 6 or not np.all(np.isfinite(values)):
        raise InputError(f"--init {text!r}: need 6 finite numbers 'x y z roll pitch yaw' (m, deg), got {len(values)}")
    x, y, z, roll, pitch, yaw = values
    T_lidar_cam = make_T(R_from_rpy(*np.radians([roll, pitch, yaw])), [x, y, z])
    return invert(T_lidar_cam)


def prior_from_tf(static_tf: dict[tuple[str, str], np.ndarray], lidar_frame: str, camera_frame: str) -> np.ndarray:
    """T_cam_lidar from the log's chained tf_static (``(parent, child) -> T_parent_child``)."""
    if (camera_frame, lidar_frame) in static_tf:
        return check_rigid(static_tf[(camera_frame, lidar_frame)], "tf_static transform")
    if (lidar_frame, camera_frame) in static_tf:
        return invert(check_rigid(static_tf[(lidar_frame, camera_frame)], "tf_static transform"))
    known = sorted({f for pair in static_tf for f in pair})
    raise InputError(
        f"--init tf: tf_static has no chain between LiDAR frame {lidar_frame!r} and camera frame "
        f"{camera_frame!r} (frames in the log: {', '.join(known) or 'none'}); pass the prior as numbers instead"
    )


def resolve_prior(spec: str | None, static_tf=None, lidar_frame: str = "", camera_frame: str = "") -> np.ndarray | None:
    """``--init`` -> T_cam_lidar (4, 4), or None when no prior is given.

    static_tf is a callable returning the log's chained tf_static (read only when ``spec == "tf"``).
    """
    if spec is None or spec == "":
        return None
    if spec == "tf":
        return prior_from_tf(static_tf() if callable(static_tf) else (static_tf or {}), lidar_frame, camera_frame)
    path = Path(spec)
    if path.suffix.lower() in (".yaml", ".yml", ".json") or path.exists():
        if not path.exists():
            raise InputError(f"--init {spec}: no such file; give a calibration.yaml, 'tf' or 'x y z roll pitch yaw'")
        from calib.export.canonical import read_calibration

        return read_calibration(path).T_cam_lidar
    T = prior_from_numbers(spec)
    try:
        return check_rigid(T, "--init prior")
    except GeometryError as err:  # cannot happen for numbers, kept for symmetry with files
        raise InputError(str(err)) from err
