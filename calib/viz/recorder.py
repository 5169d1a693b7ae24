"""The recorder interface, its do-nothing default and the factory. rerun is imported only on demand."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from calib.types import CameraModel


class Recorder(Protocol):
    """What the pipeline logs. Frames: T_cam_lidar maps LiDAR points into the camera optical frame."""

    def log_lidar(self, xyz: np.ndarray, intensity: np.ndarray | None = None) -> None: ...
    def log_camera(self, camera_name: str, camera: CameraModel, T_cam_lidar: np.ndarray) -> None: ...
    def log_frame(self, frame_index: int, camera_name: str, image_rgb: np.ndarray, camera: CameraModel,
                  xyz_lidar: np.ndarray, overlays: dict[str, np.ndarray],
                  correspondences: tuple[np.ndarray, np.ndarray] | None = None) -> None: ...
    def log_frame_scalars(self, frame_index: int, rot_dev_deg: float, trans_dev_m: float, inliers: int,
                          rmse_px: float) -> None: ...
    def close(self) -> Path | None: ...


class NullRecorder:
    """Same methods as RerunRecorder, doing nothing (``--no-rerun``)."""

    path: Path | None = None

    def log_lidar(self, xyz: np.ndarray, intensity: np.ndarray | None = None) -> None:
        pass

    def log_camera(self, camera_name: str, camera: CameraModel, T_cam_lidar: np.ndarray) -> None:
        pass

    def log_frame(self, frame_index: int, camera_name: str, image_rgb: np.ndarray, camera: CameraModel,
                  xyz_lidar: np.ndarray, overlays: dict[str, np.ndarray],
                  correspondences: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        pass

    def log_frame_scalars(self, frame_index: int, rot_dev_deg: float, trans_dev_m: float, inliers: int,
                          rmse_px: float) -> None:
        pass

    def close(self) -> None:
        return None

    def __enter__(self) -> NullRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def make_recorder(path: str | os.PathLike | None, application_id: str = "calib", spawn: bool = False,
                  **kwargs: Any) -> Recorder:
    """A RerunRecorder writing ``path`` (e.g. out/run.rrd), or a NullRecorder for ``None``.

    ``spawn=True`` also streams to a viewer when a display exists (``calib run --spawn``).
    """
    if path is None:
        return NullRecorder()
    from calib.viz.rerun import RerunRecorder

    return RerunRecorder(path, application_id=application_id, spawn=spawn, **kwargs)


def view_run(out_dir: str | os.PathLike) -> Any:
    """Open OUT_DIR/run.rrd (or a .rrd path) in the Rerun viewer; see calib.viz.rerun.view_run."""
    from calib.viz.rerun import view_run as _view_run

    return _view_run(out_dir)
