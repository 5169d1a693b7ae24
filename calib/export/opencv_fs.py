"""OpenCV FileStorage YAML in the Autoware.AI ``autoware_camera_lidar_calibrator`` layout (formats.md §4):
CameraExtrinsicMat (4x4, the camera pose in the LiDAR frame, T_lidar_camera), CameraMat (3x3),
DistCoeff (1xN), ImageSize [w, h], ReprojectionError, DistModel. Written and read with cv2.FileStorage
(plain YAML parsers choke on the %YAML:1.0 header and the !!opencv-matrix tag).
"""

from __future__ import annotations

import math

import numpy as np

from calib.errors import InputError
from calib.export.canonical import CalibrationResult
from calib.export.registry import Format, ReadBack, register
from calib.geometry import se3
from calib.types import DISTORTION_MODELS, CameraModel


def _cv2():
    import cv2  # imported here: only this format needs it

    return cv2


def write_opencv(result: CalibrationResult, **_: object) -> str:
    cv2 = _cv2()
    fs = cv2.FileStorage("calib.yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML)
    fs.writeComment(f"calib extrinsic (calib_version 1, created {result.created}). CameraExtrinsicMat is the camera "
                    "pose in the LiDAR frame (T_lidar_camera, optical camera frame).", False)
    fs.write("CameraExtrinsicMat", np.ascontiguousarray(result.T_lidar_cam, dtype=np.float64))
    fs.write("CameraMat", np.ascontiguousarray(result.camera.K, dtype=np.float64))
    fs.write("DistCoeff", np.ascontiguousarray(result.camera.D.reshape(1, -1), dtype=np.float64))
    fs.startWriteStruct("ImageSize", cv2.FileNode_SEQ | cv2.FileNode_FLOW)
    fs.write("", int(result.camera.width))
    fs.write("", int(result.camera.height))
    fs.endWriteStruct()
    rmse = float(result.reprojection_rmse_px)
    fs.write("ReprojectionError", rmse if math.isfinite(rmse) else 0.0)
    fs.write("DistModel", result.camera.distortion_model)
    text = fs.releaseAndGetString()
    # OpenCV 5 writes '%YAML 1.2'; the Autoware.AI era (OpenCV 3/4) files say '%YAML:1.0', which every
    # OpenCV reader accepts, so write that.
    if text.startswith("%YAML 1.2"):
        text = "%YAML:1.0" + text[len("%YAML 1.2"):]
    return text


def read_opencv(text: str, **_: object) -> ReadBack:
    """Read the FileStorage text with cv2 -> T_cam_lidar and the camera model."""
    cv2 = _cv2()
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except cv2.error as err:
        raise InputError(f"OpenCV FileStorage: cannot parse ({err.msg.strip()})") from None

    def mat(key: str, shape: tuple[int, int] | None) -> np.ndarray:
        node = fs.getNode(key)
        m = None if node.empty() else node.mat()
        if m is None or (shape is not None and m.shape != shape):
            raise InputError(f"OpenCV FileStorage: {key} missing or not a {shape} matrix")
        return np.asarray(m, dtype=np.float64)

    T_lidar_cam = mat("CameraExtrinsicMat", (4, 4))
    if not se3.is_rigid(T_lidar_cam):
        raise InputError("OpenCV FileStorage: CameraExtrinsicMat is not a rigid transform")
    camera = None
    if not fs.getNode("CameraMat").empty():
        size = fs.getNode("ImageSize")
        if size.empty() or size.size() != 2:
            raise InputError("OpenCV FileStorage: ImageSize must be [width, height]")
        dm = fs.getNode("DistModel")
        model = dm.string() if not dm.empty() else "plumb_bob"
        D = mat("DistCoeff", None).reshape(-1)
        camera = CameraModel(K=mat("CameraMat", (3, 3)), D=D, width=int(size.at(0).real()),
                             height=int(size.at(1).real()),
                             distortion_model=model if model in DISTORTION_MODELS else "plumb_bob")
    fs.release()
    return ReadBack(se3.invert(T_lidar_cam), "lidar", "camera", camera)


register(Format("opencv", "OpenCV FileStorage YAML (Autoware.AI calibrator layout; CameraExtrinsicMat = T_lidar_camera)",
                "camera_lidar_calibration.yaml", write_opencv, read_opencv, {}))
