"""The canonical calibration.yaml (version 1, design.md): the one file every export is generated from.

``write_calibration`` writes it atomically; ``read_calibration`` reads YAML or JSON (JSON is YAML) and
validates it, raising one ``InputError`` that names the bad key and the fix. Torch-free and rerun-free:
``calib export`` imports only this, numpy, PyYAML and calib.geometry.se3.

Frames: ``T_cam_lidar`` maps LiDAR points into the camera *optical* frame (x right, y down, z forward);
``T_lidar_cam`` is its inverse. The covariance is over the left, decoupled tangent (``se3.perturb``):
rotation first (rad), then translation (m).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from calib.errors import InputError
from calib.export.atomic import atomic_write_text
from calib.geometry import se3
from calib.types import DISTORTION_MODELS, CameraModel

CALIB_VERSION = 1
VERDICTS = ("PASS", "WARN", "FAIL")
# A file written by us round-trips to ~1e-16; 1e-6 leaves room for hand edits with 7 printed digits.
_CONSISTENCY_TOL = 1e-6


def utc_now_iso() -> str:
    """Current UTC time as ``2026-12-14T12:00:00Z`` (the ``created`` field's format)."""
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass
class CalibrationResult:
    """Everything calibration.yaml holds.

    T_cam_lidar: (4, 4) float64, LiDAR -> camera optical frame. covariance_6x6: (6, 6), tangent order
    [rotation (rad), translation (m)], 1-sigma squared. ``heldout_rmse_px`` / ``reprojection_rmse_px`` may be
    NaN when not measured (written as ``.nan``).
    """

    T_cam_lidar: np.ndarray
    camera: CameraModel
    camera_topic: str = ""
    camera_frame_id: str = ""
    lidar_topic: str = ""
    lidar_frame_id: str = ""
    covariance_6x6: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    verdict: str = "WARN"
    reasons: list[str] = field(default_factory=list)
    frames_total: int = 0
    frames_used: int = 0
    inlier_ratio: float = 0.0
    reprojection_rmse_px: float = float("nan")
    heldout_rmse_px: float = float("nan")
    method: dict[str, Any] = field(default_factory=dict)
    log: str = ""
    created: str = field(default_factory=utc_now_iso)

    def __post_init__(self) -> None:
        self.T_cam_lidar = np.asarray(self.T_cam_lidar, dtype=np.float64).reshape(4, 4)
        self.covariance_6x6 = np.asarray(self.covariance_6x6, dtype=np.float64).reshape(6, 6)

    @property
    def T_lidar_cam(self) -> np.ndarray:
        """(4, 4) camera optical frame -> LiDAR (the camera's pose in the LiDAR frame)."""
        return se3.invert(self.T_cam_lidar)

    @property
    def rotation_sigma_deg(self) -> np.ndarray:
        """(3,) 1-sigma of the rotation tangent components, degrees."""
        return np.degrees(np.sqrt(np.clip(np.diag(self.covariance_6x6)[:3], 0.0, None)))

    @property
    def translation_sigma_m(self) -> np.ndarray:
        """(3,) 1-sigma of the translation components, metres."""
        return np.sqrt(np.clip(np.diag(self.covariance_6x6)[3:], 0.0, None))


# --------------------------------------------------------------------------------------------- writing


def _plain(value: Any) -> Any:
    """numpy scalars/arrays, tuples and Paths -> plain Python so that yaml.safe_dump accepts them."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def _pose_block(T: np.ndarray) -> dict[str, Any]:
    return {
        "matrix": [[float(x) for x in row] for row in T],
        "translation_m": [float(x) for x in T[:3, 3]],
        "quat_xyzw": [float(x) for x in se3.quat_xyzw_from_R(T[:3, :3])],
    }


def calibration_to_dict(result: CalibrationResult) -> dict[str, Any]:
    """The canonical version-1 mapping (key order as design.md), plain Python types only."""
    se3.check_rigid(result.T_cam_lidar)
    cam = result.camera
    return {
        "calib_version": CALIB_VERSION,
        "created": str(result.created),
        "log": str(result.log),
        "camera": {
            "topic": result.camera_topic,
            "frame_id": result.camera_frame_id,
            "width": int(cam.width),
            "height": int(cam.height),
            "distortion_model": cam.distortion_model,
            "K": [[float(x) for x in row] for row in cam.K],
            "D": [float(x) for x in cam.D],
        },
        "lidar": {"topic": result.lidar_topic, "frame_id": result.lidar_frame_id},
        "T_cam_lidar": _pose_block(result.T_cam_lidar),
        "T_lidar_cam": _pose_block(result.T_lidar_cam),
        "uncertainty": {
            "rotation_deg": [float(x) for x in result.rotation_sigma_deg],
            "translation_m": [float(x) for x in result.translation_sigma_m],
            "covariance_6x6": [[float(x) for x in row] for row in result.covariance_6x6],
        },
        "quality": {
            "verdict": result.verdict,
            "reasons": [str(r) for r in result.reasons],
            "frames_total": int(result.frames_total),
            "frames_used": int(result.frames_used),
            "inlier_ratio": float(result.inlier_ratio),
            "reprojection_rmse_px": float(result.reprojection_rmse_px),
            "heldout_rmse_px": float(result.heldout_rmse_px),
        },
        "method": _plain(result.method),
    }


def _nan_to_none(value: Any) -> Any:
    """JSON has no NaN: unmeasured values become null (read back as NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return value


def dump_calibration_json(result: CalibrationResult) -> str:
    """The canonical mapping as JSON text (NaN written as null)."""
    import json
    import re

    text = json.dumps(_nan_to_none(calibration_to_dict(result)), indent=2, allow_nan=False)
    # indent=2 puts every number on its own line; keep each list of numbers (a matrix row) on one line.
    text = re.sub(r"\[\s+([-+0-9.eE,\s]+?|null)\s+\]",
                  lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text)
    return text + "\n"


def dump_calibration_yaml(result: CalibrationResult) -> str:
    """calibration.yaml text. Lists of numbers are written in flow style, floats with full precision."""
    header = "# calib calibration result (calib_version 1). T_a_b maps points from frame b into frame a;\n"
    header += "# the camera frame is the optical frame (x right, y down, z forward).\n"
    body = yaml.safe_dump(calibration_to_dict(result), sort_keys=False, default_flow_style=None, width=10**6)
    return header + body


def write_calibration(path: str | os.PathLike, result: CalibrationResult) -> Path:
    """Write ``result`` as calibration.yaml to ``path`` atomically (temp file + os.replace).

    A ``.json`` suffix writes the same mapping as JSON. Returns the path. Raises GeometryError when
    T_cam_lidar is not rigid, OutputError when the file cannot be written.
    """
    if str(path).lower().endswith(".json"):
        text = dump_calibration_json(result)
    else:
        text = dump_calibration_yaml(result)
    return atomic_write_text(path, text)


# --------------------------------------------------------------------------------------------- reading


class _Reader:
    """Walks the mapping and raises one InputError naming the key (``camera.K``) and the fix."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, problem: str, fix: str = "regenerate it with `calib run`") -> InputError:
        return InputError(f"{self.source}: {key} {problem}; {fix}")

    def get(self, d: Any, key: str, dotted: str) -> Any:
        if not isinstance(d, dict) or key not in d:
            raise self.fail(dotted, "is missing")
        return d[key]

    def mapping(self, d: Any, key: str, dotted: str) -> dict:
        v = self.get(d, key, dotted)
        if not isinstance(v, dict):
            raise self.fail(dotted, f"must be a mapping, got {type(v).__name__}")
        return v

    def array(self, d: Any, key: str, dotted: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        v = self.get(d, key, dotted)
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(dotted, "must be numbers") from None
        if shape is not None and a.shape != shape:
            raise self.fail(dotted, f"must have shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise self.fail(dotted, "contains NaN or inf")
        return a

    def number(self, d: Any, key: str, dotted: str, allow_nan: bool = False) -> float:
        v = self.get(d, key, dotted)
        if v is None and allow_nan:
            return float("nan")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(dotted, f"must be a number, got {v!r}")
        if not allow_nan and not math.isfinite(v):
            raise self.fail(dotted, "must be finite")
        return float(v)

    def integer(self, d: Any, key: str, dotted: str) -> int:
        v = self.get(d, key, dotted)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise self.fail(dotted, f"must be a non-negative integer, got {v!r}")
        return int(v)

    def string(self, d: Any, key: str, dotted: str) -> str:
        v = self.get(d, key, dotted)
        if v is None:
            return ""
        if not isinstance(v, (str, int, float, _dt.date)):
            raise self.fail(dotted, f"must be a string, got {type(v).__name__}")
        if isinstance(v, _dt.datetime):
            # An unquoted ISO timestamp is parsed by YAML as a datetime: give back the text form.
            if v.tzinfo is not None:
                v = v.astimezone(_dt.UTC).replace(tzinfo=None)
            return v.strftime("%Y-%m-%dT%H:%M:%SZ")
        return str(v)

    def pose(self, d: dict, key: str) -> np.ndarray:
        block = self.mapping(d, key, key)
        T = self.array(block, "matrix", f"{key}.matrix", (4, 4))
        if not se3.is_rigid(T):
            raise self.fail(f"{key}.matrix", "is not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)")
        t = self.array(block, "translation_m", f"{key}.translation_m", (3,))
        if np.max(np.abs(t - T[:3, 3])) > _CONSISTENCY_TOL:
            raise self.fail(f"{key}.translation_m", "disagrees with the last column of the matrix",
                            "edit both together or regenerate the file")
        q = self.array(block, "quat_xyzw", f"{key}.quat_xyzw", (4,))
        if abs(np.linalg.norm(q) - 1.0) > 1e-5:
            raise self.fail(f"{key}.quat_xyzw", f"is not a unit quaternion (norm {np.linalg.norm(q):.6f})")
        q_m = np.asarray(se3.quat_xyzw_from_R(T[:3, :3]))
        if min(np.max(np.abs(q - q_m)), np.max(np.abs(q + q_m))) > 1e-5:
            raise self.fail(f"{key}.quat_xyzw", "disagrees with the rotation of the matrix",
                            "edit both together or regenerate the file")
        return T


def calibration_from_dict(data: Any, source: str = "calibration.yaml") -> CalibrationResult:
    """Validate a parsed calibration mapping and build the result. Raises InputError naming the bad key."""
    r = _Reader(source)
    if not isinstance(data, dict):
        raise InputError(f"{source}: not a calibration file (top level is not a mapping); pass the "
                         "calibration.yaml written by `calib run`")
    version = data.get("calib_version")
    if version is None:
        raise InputError(f"{source}: no calib_version key, so this is not a calib calibration.yaml; pass the "
                         "calibration.yaml written by `calib run`")
    if version != CALIB_VERSION:
        raise InputError(f"{source}: calib_version {version!r} is not supported (this calib reads version "
                         f"{CALIB_VERSION}); regenerate it with this version of `calib run`")

    cam = r.mapping(data, "camera", "camera")
    model = r.string(cam, "distortion_model", "camera.distortion_model")
    if model not in DISTORTION_MODELS:
        raise r.fail("camera.distortion_model", f"{model!r} is unknown", f"use one of {', '.join(DISTORTION_MODELS)}")
    K = r.array(cam, "K", "camera.K", (3, 3))
    if K[0, 0] <= 0 or K[1, 1] <= 0 or np.any(K[2] != [0.0, 0.0, 1.0]) or K[1, 0] != 0 or K[2, 0] != 0:
        raise r.fail("camera.K", "is not a pinhole matrix [[fx,s,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0")
    D = r.array(cam, "D", "camera.D")
    if D.ndim != 1:
        raise r.fail("camera.D", f"must be a flat list, got shape {D.shape}")
    width = r.integer(cam, "width", "camera.width")
    height = r.integer(cam, "height", "camera.height")
    if width == 0 or height == 0:
        raise r.fail("camera.width/height", "must be positive")
    camera = CameraModel(K=K, D=D, width=width, height=height, distortion_model=model)
    lidar = r.mapping(data, "lidar", "lidar")

    T_cam_lidar = r.pose(data, "T_cam_lidar")
    T_lidar_cam = r.pose(data, "T_lidar_cam")
    if np.max(np.abs(T_lidar_cam @ T_cam_lidar - np.eye(4))) > _CONSISTENCY_TOL:
        raise r.fail("T_lidar_cam", "is not the inverse of T_cam_lidar", "edit both together or regenerate the file")

    unc = r.mapping(data, "uncertainty", "uncertainty")
    cov = r.array(unc, "covariance_6x6", "uncertainty.covariance_6x6", (6, 6))
    if np.max(np.abs(cov - cov.T)) > 1e-9 * max(1.0, float(np.max(np.abs(cov)))) or np.any(np.diag(cov) < 0):
        raise r.fail("uncertainty.covariance_6x6", "is not a symmetric matrix with a non-negative diagonal")

    qual = r.mapping(data, "quality", "quality")
    verdict = r.string(qual, "verdict", "quality.verdict")
    if verdict not in VERDICTS:
        raise r.fail("quality.verdict", f"{verdict!r} is unknown", "use PASS, WARN or FAIL")
    reasons = qual.get("reasons") or []
    if not isinstance(reasons, list):
        raise r.fail("quality.reasons", "must be a list of strings")
    method = data.get("method") or {}
    if not isinstance(method, dict):
        raise r.fail("method", "must be a mapping")

    return CalibrationResult(
        T_cam_lidar=T_cam_lidar,
        camera=camera,
        camera_topic=r.string(cam, "topic", "camera.topic"),
        camera_frame_id=r.string(cam, "frame_id", "camera.frame_id"),
        lidar_topic=r.string(lidar, "topic", "lidar.topic"),
        lidar_frame_id=r.string(lidar, "frame_id", "lidar.frame_id"),
        covariance_6x6=cov,
        verdict=verdict,
        reasons=[str(x) for x in reasons],
        frames_total=r.integer(qual, "frames_total", "quality.frames_total"),
        frames_used=r.integer(qual, "frames_used", "quality.frames_used"),
        inlier_ratio=r.number(qual, "inlier_ratio", "quality.inlier_ratio", allow_nan=True),
        reprojection_rmse_px=r.number(qual, "reprojection_rmse_px", "quality.reprojection_rmse_px", allow_nan=True),
        heldout_rmse_px=r.number(qual, "heldout_rmse_px", "quality.heldout_rmse_px", allow_nan=True),
        method=method,
        log=r.string(data, "log", "log") if "log" in data else "",
        created=r.string(data, "created", "created") if "created" in data else "",
    )


def read_calibration(path: str | os.PathLike) -> CalibrationResult:
    """Read and validate a calibration.yaml (or the same mapping as .json).

    Checks the schema version, the keys and shapes, that T_cam_lidar is rigid, that T_lidar_cam is its
    inverse and that translation/quaternion agree with each matrix. Raises InputError with one line naming
    the problem and the fix.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{p}: no such file; pass the calibration.yaml written by `calib run`") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{p}: cannot be read ({err}); pass the calibration.yaml written by `calib run`") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"{p}: not valid YAML{where}; fix the syntax or regenerate it with `calib run`") from err
    return calibration_from_dict(data, source=str(p))
