"""Vehicle-stack exports: Autoware ``sensor_kit_calibration.yaml`` and Apollo ``*_extrinsics.yaml``.

Schemas and conventions from docs/formats.md §1-2 (the stacks' own files).
"""

from __future__ import annotations

import numpy as np
import yaml

from calib.errors import InputError
from calib.export.canonical import CalibrationResult
from calib.export.registry import (
    Format,
    ReadBack,
    camera_frame,
    lidar_frame,
    num,
    opt_choice,
    opt_pose6,
    opt_str,
    register,
)
from calib.geometry import se3


def _load_yaml(text: str, what: str) -> dict:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise InputError(f"{what}: not valid YAML ({err})") from err
    if not isinstance(data, dict):
        raise InputError(f"{what}: top level is not a mapping")
    return data


# ------------------------------------------------------------------------------------------- Autoware


def autoware_camera_link(optical_frame: str) -> str:
    """Autoware's camera body frame name for an optical frame name: ``camera0/camera_optical_link`` ->
    ``camera0/camera_link``; anything else -> ``camera0/camera_link``."""
    if optical_frame.endswith("camera_optical_link"):
        return optical_frame[: -len("camera_optical_link")] + "camera_link"
    return "camera0/camera_link"


def _rpy_entry(T: np.ndarray, indent: str) -> list[str]:
    roll, pitch, yaw = se3.rpy_from_R(T[:3, :3])
    # tier4's CalibratorBase writes 6 decimals: 1 um and 1 urad, far below any calibration's uncertainty.
    vals = dict(zip(("x", "y", "z"), T[:3, 3], strict=True)) | {"roll": roll, "pitch": pitch, "yaw": yaw}
    return [f"{indent}{k}: {v:.6f}".replace("-0.000000", "0.000000") for k, v in vals.items()]


def write_autoware(result: CalibrationResult, **options: object) -> str:
    """Autoware sensor_kit_calibration.yaml: ``{parent: {child: {x, y, z, roll, pitch, yaw}}}`` (m, rad,
    URDF rpy R = Rz(yaw) Ry(pitch) Rx(roll)), value = pose of child in parent.

    The child is the camera *body* frame ``cameraN/camera_link`` (x forward), not the optical frame calib
    estimates: Autoware's monocular_camera.xacro adds the optical link below it with rpy (-pi/2, 0, -pi/2).
    So T_parent_camera_link = T_parent_lidar @ T_lidar_optical @ T_optical_body.
    Options: parent_frame (default: the LiDAR frame), child_frame (default derived, camera0/camera_link),
    parent_to_lidar 'x,y,z,roll,pitch,yaw' (pose of the LiDAR in parent, e.g. sensor_kit_base_link ->
    velodyne_top_base_link; default identity: parent is the LiDAR frame), lidar_child (LiDAR entry name when
    parent_to_lidar is given), schema 'nested' (current Autoware) | 'flat' (legacy 'parent2cameraN' keys).
    """
    T_parent_lidar = opt_pose6(options, "parent_to_lidar")
    parent = opt_str(options, "parent_frame", "sensor_kit_base_link" if T_parent_lidar is not None
                     else lidar_frame(result))
    child = opt_str(options, "child_frame", autoware_camera_link(camera_frame(result)))
    schema = opt_choice(options, "schema", "nested", ("nested", "flat"))
    T_pl = np.eye(4) if T_parent_lidar is None else T_parent_lidar
    T_parent_body = T_pl @ result.T_lidar_cam @ se3.T_OPTICAL_FROM_BODY
    lines = [
        "# calib extrinsic for Autoware (calib_version 1, created " + str(result.created) + ").",
        f"# '{child}' is the camera BODY frame (x forward, y left, z up), as Autoware expects: calib estimated",
        f"# the optical frame '{camera_frame(result)}' and converted it with Autoware's fixed",
        "# camera_link -> camera_optical_link joint, rpy (-pi/2, 0, -pi/2).",
        "# Values: pose of the child in the parent, metres and radians, URDF rpy R = Rz(yaw) Ry(pitch) Rx(roll).",
    ]
    if T_parent_lidar is None:
        lines.append("# Parent is the LiDAR frame itself; pass parent_to_lidar to express it in your sensor kit.")
    entries = [(child, T_parent_body)]
    if T_parent_lidar is not None:
        entries.append((opt_str(options, "lidar_child", lidar_frame(result)), T_parent_lidar))
    if schema == "nested":
        lines.append(f"{parent}:")
        for name, T in entries:
            lines.append(f"  {name}:")
            lines += _rpy_entry(T, "    ")
    else:
        for name, T in entries:
            lines.append(f"{parent}2{name.split('/')[0]}:")
            lines += _rpy_entry(T, "  ")
    return "\n".join(lines) + "\n"


def _entry_T(entry: object, where: str) -> np.ndarray:
    if not isinstance(entry, dict):
        raise InputError(f"{where}: expected a mapping with x, y, z, roll, pitch, yaw")
    try:
        vals = [float(entry[k]) for k in ("x", "y", "z", "roll", "pitch", "yaw")]
    except KeyError as err:
        raise InputError(f"{where}: missing key {err.args[0]!r}") from None
    except (TypeError, ValueError):
        raise InputError(f"{where}: x, y, z, roll, pitch, yaw must be numbers") from None
    return se3.make_T(se3.R_from_rpy(*vals[3:]), vals[:3])


def read_autoware_entries(text: str) -> dict[tuple[str, str], np.ndarray]:
    """All {(parent, child): T_parent_child} of a nested (or flat 'parent2child') Autoware file."""
    data = _load_yaml(text, "Autoware calibration")
    out: dict[tuple[str, str], np.ndarray] = {}
    for parent, children in data.items():
        if isinstance(children, dict) and "x" in children:  # flat legacy key 'parent2child'
            p, _, c = str(parent).rpartition("2")
            out[(p, c)] = _entry_T(children, str(parent))
            continue
        if not isinstance(children, dict):
            raise InputError(f"Autoware calibration: {parent!r} must map child frames to poses")
        for child, entry in children.items():
            out[(str(parent), str(child))] = _entry_T(entry, f"{parent}.{child}")
    return out


def read_autoware(text: str, child_frame: str | None = None, parent_to_lidar: object = None,
                  **_: object) -> ReadBack:
    """Read the camera entry back and undo the body-frame and kit-frame conversions -> T_cam_lidar."""
    entries = read_autoware_entries(text)
    cams = [(k, T) for k, T in entries.items() if (child_frame and k[1] == child_frame)
            or (not child_frame and "camera" in k[1])]
    if not cams:
        raise InputError("no camera entry in the Autoware calibration: pass child_frame=NAME")
    (parent, child), T_parent_body = cams[0]
    T_pl = opt_pose6({"parent_to_lidar": parent_to_lidar}, "parent_to_lidar")
    T_pl = np.eye(4) if T_pl is None else T_pl
    T_lidar_optical = se3.invert(T_pl) @ T_parent_body @ se3.invert(se3.T_OPTICAL_FROM_BODY)
    return ReadBack(se3.invert(T_lidar_optical), parent, child)


register(Format("autoware", "Autoware sensor_kit_calibration.yaml (camera_link body frame, URDF rpy)",
                "sensor_kit_calibration.yaml", write_autoware, read_autoware,
                {"parent_frame": "parent key (default: LiDAR frame, or sensor_kit_base_link with parent_to_lidar)",
                 "child_frame": "camera entry (default camera0/camera_link)",
                 "parent_to_lidar": "'x,y,z,roll,pitch,yaw' pose of the LiDAR in the parent frame",
                 "lidar_child": "LiDAR entry name written with parent_to_lidar (default: LiDAR frame_id)",
                 "schema": "nested (current) | flat (legacy parent2cameraN keys)"}))


# --------------------------------------------------------------------------------------------- Apollo


def write_apollo(result: CalibrationResult, **options: object) -> str:
    """Apollo camera extrinsics (a ROS1 TransformStamped dump): frame_id = LiDAR, child_frame_id = camera
    (optical), transform = T_lidar_camera, rotation as quaternion x, y, z, w. No euler_angles_degree: Apollo's
    own writer swaps yaw and roll there, so readers must use the quaternion anyway.
    Options: parent_frame (e.g. velodyne128), child_frame (e.g. front_6mm)."""
    parent = opt_str(options, "parent_frame", lidar_frame(result))
    child = opt_str(options, "child_frame", camera_frame(result))
    T = result.T_lidar_cam
    q = se3.quat_xyzw_from_R(T[:3, :3])
    return "\n".join([
        f"# calib extrinsic for Apollo: pose of camera '{child}' in LiDAR '{parent}' (T_lidar_camera),",
        f"# calib_version 1, created {result.created}.",
        "header:", "  seq: 0", "  stamp:", "    secs: 0", "    nsecs: 0", f"  frame_id: {parent}",
        f"child_frame_id: {child}",
        "transform:", "  translation:",
        *[f"    {k}: {num(v)}" for k, v in zip("xyz", T[:3, 3], strict=True)],
        "  rotation:",
        *[f"    {k}: {num(v)}" for k, v in zip("xyzw", q, strict=True)],
        "",
    ])


def read_apollo(text: str, **_: object) -> ReadBack:
    """Parse an Apollo extrinsics file (the quaternion is authoritative) -> T_cam_lidar."""
    data = _load_yaml(text, "Apollo extrinsics")
    try:
        tr, rot = data["transform"]["translation"], data["transform"]["rotation"]
        t = [float(tr[k]) for k in "xyz"]
        q = [float(rot[k]) for k in "xyzw"]
        parent = str(data["header"]["frame_id"])
        child = str(data["child_frame_id"])
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"Apollo extrinsics: missing or bad field ({err}); expected header.frame_id, "
                         "child_frame_id, transform.translation.{x,y,z}, transform.rotation.{x,y,z,w}") from None
    T_lidar_cam = se3.make_T(se3.R_from_quat_xyzw(q), t)
    return ReadBack(se3.invert(T_lidar_cam), parent, child)


register(Format("apollo", "Apollo <camera>_extrinsics.yaml (T_lidar_camera, quaternion xyzw)",
                "camera_extrinsics.yaml", write_apollo, read_apollo,
                {"parent_frame": "header.frame_id (default: LiDAR frame_id)",
                 "child_frame": "child_frame_id (default: camera frame_id)"}))
