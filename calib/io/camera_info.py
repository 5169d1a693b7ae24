"""Camera intrinsics from CameraInfo messages and from intrinsics files.

CameraInfo: ROS1 spells the matrices ``K``/``D`` and ROS2 ``k``/``d`` (same meaning: K row-major 3x3,
D in the order of ``distortion_model``). Files: the ROS camera_info YAML written by
camera_calibration_parsers / cameracalibrator (``ost.yaml``, formats.md §3), a CameraInfo message dump
(Apollo's ``*_intrinsics.yaml``, formats.md §2), and OpenCV FileStorage YAML (formats.md §4, read with
cv2.FileStorage because plain YAML parsers reject ``%YAML:1.0`` and ``!!opencv-matrix``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import IntrinsicsError
from calib.types import DISTORTION_MODELS, CameraModel

# ROS names -> calib.types names ("fisheye" is the Kannala-Brandt model some distros call equidistant).
_MODEL_ALIASES = {"plumb_bob": "plumb_bob", "radtan": "plumb_bob", "rational_polynomial": "rational_polynomial",
                  "equidistant": "equidistant", "fisheye": "equidistant", "none": "none"}


def _model_name(name: str, D: np.ndarray, source: str) -> str:
    name = (name or "").strip().lower()
    if not name:
        return "plumb_bob" if np.any(D != 0) else "none"  # camera_calibration_parsers' default
    if name not in _MODEL_ALIASES:
        raise IntrinsicsError(f"{source}: distortion model {name!r} is not supported: use one of {DISTORTION_MODELS}")
    return _MODEL_ALIASES[name]


def make_camera(K: Any, D: Any, width: int, height: int, model: str, source: str) -> CameraModel:
    """Validated CameraModel; ``source`` names where the numbers came from, for the error message."""
    K = np.asarray(K, dtype=np.float64).reshape(-1)
    if K.size != 9:
        raise IntrinsicsError(f"{source}: camera matrix has {K.size} values, expected 9: fix the file")
    K = K.reshape(3, 3)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise IntrinsicsError(f"{source}: focal lengths fx={K[0, 0]}, fy={K[1, 1]} (uncalibrated camera): pass --intrinsics cam.yaml")
    D = np.asarray(D if D is not None else [], dtype=np.float64).reshape(-1)
    name = _model_name(model, D, source)
    if name == "equidistant" and D.size != 4:
        raise IntrinsicsError(f"{source}: equidistant (fisheye) needs 4 coefficients, got {D.size}: fix the file")
    return CameraModel(K=K, D=D, width=int(width), height=int(height), distortion_model=name)


def camera_from_info(msg: Any, topic: str = "CameraInfo") -> CameraModel:
    """sensor_msgs/CameraInfo (ROS1 ``K``/``D`` or ROS2 ``k``/``d``) -> CameraModel."""
    K = getattr(msg, "k", None)
    if K is None:
        K = getattr(msg, "K", None)
    D = getattr(msg, "d", None)
    if D is None:
        D = getattr(msg, "D", None)
    if K is None:
        raise IntrinsicsError(f"CameraInfo on {topic} has no K/k field: pass --intrinsics cam.yaml")
    return make_camera(np.asarray(K), np.asarray(D if D is not None else []), int(msg.width), int(msg.height),
                       str(msg.distortion_model), f"CameraInfo on {topic}")


def _matrix_data(node: Any) -> list[float]:
    """``{rows, cols, data}`` (camera_calibration_parsers) or a plain list."""
    if isinstance(node, dict):
        return list(node.get("data", []))
    return list(node)


def _from_ros_yaml(doc: dict, source: str) -> CameraModel:
    if "camera_matrix" in doc:  # camera_calibration_parsers / ost.yaml
        return make_camera(_matrix_data(doc["camera_matrix"]), _matrix_data(doc.get("distortion_coefficients", [])),
                           doc.get("image_width", 0), doc.get("image_height", 0), doc.get("distortion_model", ""), source)
    for k_key, d_key in (("K", "D"), ("k", "d")):  # a CameraInfo message dump (Apollo intrinsics)
        if k_key in doc:
            return make_camera(doc[k_key], doc.get(d_key, []), doc.get("width", 0), doc.get("height", 0),
                               doc.get("distortion_model", ""), source)
    raise IntrinsicsError(f"{source}: no camera_matrix or K key: pass a ROS camera_info YAML or an OpenCV FileStorage YAML")


def _from_opencv(path: Path, source: str) -> CameraModel:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise IntrinsicsError(f"{source}: OpenCV cannot parse it: write it with cv2.FileStorage")
    try:
        def first(*keys: str) -> Any:
            for key in keys:
                node = fs.getNode(key)
                if not node.empty():
                    return node
            return None

        k_node = first("camera_matrix", "CameraMat", "cameraMatrix", "K")
        if k_node is None:
            raise IntrinsicsError(f"{source}: no camera_matrix / CameraMat key: fix the file")
        K = k_node.mat() if k_node.isMap() else np.array([k_node.at(i).real() for i in range(k_node.size())])
        d_node = first("distortion_coefficients", "DistCoeff", "distCoeffs", "D")
        D = np.zeros(0) if d_node is None else (d_node.mat() if d_node.isMap() else
                                                np.array([d_node.at(i).real() for i in range(d_node.size())]))
        width = height = 0
        size = first("ImageSize", "image_size")
        if size is not None and size.size() >= 2:
            width, height = int(size.at(0).real()), int(size.at(1).real())
        for wkey, hkey in (("image_width", "image_height"), ("width", "height")):
            w_node, h_node = fs.getNode(wkey), fs.getNode(hkey)
            if not w_node.empty() and not h_node.empty():
                width, height = int(w_node.real()), int(h_node.real())
        m_node = first("distortion_model", "DistModel")
        model = m_node.string() if m_node is not None else ""
    finally:
        fs.release()
    return make_camera(K, D if D is not None else [], width, height, model, source)


def load_intrinsics_file(path: str | Path) -> CameraModel:
    """Read intrinsics from a ROS camera_info YAML (ost.yaml), a CameraInfo dump or an OpenCV FileStorage YAML.

    Raises IntrinsicsError naming the file and the fix.
    """
    import yaml

    path = Path(path)
    source = f"intrinsics file {path}"
    if not path.is_file():
        raise IntrinsicsError(f"{source} does not exist: check the --intrinsics path")
    text = path.read_text(errors="replace")
    if text.lstrip().startswith("%YAML:1.") or "!!opencv-matrix" in text or path.suffix in (".xml",):
        return _from_opencv(path, source)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise IntrinsicsError(f"{source} is not valid YAML ({str(err).splitlines()[0]}): fix the file") from err
    if not isinstance(doc, dict):
        raise IntrinsicsError(f"{source} is not a YAML mapping: pass a ROS camera_info YAML or an OpenCV FileStorage YAML")
    return _from_ros_yaml(doc, source)
