"""ROS exports: ``ros-tf`` (static_transform_publisher arguments + launch snippets) and ``urdf`` (joints).

Both publish the camera's pose in the LiDAR frame, T_lidar_cam (parent = LiDAR frame, child = camera
optical frame): tf's ``header.frame_id`` is the parent and ``child_frame_id`` the child, so the transform
is T_parent_child (formats.md §6).
"""

from __future__ import annotations

import re
import shlex
import xml.etree.ElementTree as ET

import numpy as np

from calib.errors import InputError
from calib.export.canonical import CalibrationResult
from calib.export.registry import (
    Format,
    ReadBack,
    camera_frame,
    lidar_frame,
    num,
    opt_choice,
    opt_str,
    register,
)
from calib.geometry import se3

_FRAME_OPTIONS = {
    "parent_frame": "tf parent (default: the LiDAR frame_id of calibration.yaml)",
    "child_frame": "tf child (default: the camera optical frame_id of calibration.yaml)",
}


# --------------------------------------------------------------------------------------------- ros-tf


def write_ros_tf(result: CalibrationResult, **options: object) -> str:
    """static_transform_publisher commands for ROS 2 (Humble+ flag syntax) and ROS 1, plus launch snippets.

    Options: parent_frame, child_frame, ros ('both' | '1' | '2'; '2' or '1' prints only that command line),
    period_ms (ROS 1 ``tf`` publisher period, default 100).
    """
    parent = opt_str(options, "parent_frame", lidar_frame(result))
    child = opt_str(options, "child_frame", camera_frame(result))
    which = opt_choice(options, "ros", "both", ("both", "1", "2"))
    period = opt_str(options, "period_ms", "100")
    if not period.isdigit() or int(period) <= 0:
        raise InputError(f"option period_ms={period!r}: give a positive integer (milliseconds)")
    T = result.T_lidar_cam
    x, y, z = (num(v) for v in T[:3, 3])
    qx, qy, qz, qw = (num(v) for v in se3.quat_xyzw_from_R(T[:3, :3]))
    ros2_args = (f"--x {x} --y {y} --z {z} --qx {qx} --qy {qy} --qz {qz} --qw {qw} "
                 f"--frame-id {shlex.quote(parent)} --child-frame-id {shlex.quote(child)}")
    ros1_args = f"{x} {y} {z} {qx} {qy} {qz} {qw} {parent} {child} {period}"
    ros2 = f"ros2 run tf2_ros static_transform_publisher {ros2_args}"
    ros1 = f"rosrun tf static_transform_publisher {ros1_args}"
    if which == "2":
        return ros2 + "\n"
    if which == "1":
        return ros1 + "\n"
    node = re.sub(r"[^A-Za-z0-9_]", "_", f"calib_{parent}_to_{child}")
    return "\n".join([
        f"# calib extrinsic: pose of camera optical frame '{child}' in LiDAR frame '{parent}' (T_lidar_cam).",
        f"# calib_version 1, created {result.created}, log {result.log or '?'}, verdict {result.verdict}.",
        "# Pick ONE of the following; this file is a set of snippets, not a script.",
        "",
        "# ROS 2 (Humble and later: flag syntax x y z, quaternion x y z w, parent, child):",
        ros2,
        "",
        "# ROS 1 (tf package: x y z qx qy qz qw frame_id child_frame_id period_ms):",
        ros1,
        "",
        "# ROS 2 launch (XML), e.g. calib_tf.launch.xml:",
        "# <launch>",
        f'#   <node pkg="tf2_ros" exec="static_transform_publisher" name="{node}"',
        f'#         args="{ros2_args}"/>',
        "# </launch>",
        "",
        "# ROS 1 launch, e.g. calibrated_tf.launch:",
        "# <launch>",
        f'#   <node pkg="tf" type="static_transform_publisher" name="{node}" args="{ros1_args}"/>',
        "# </launch>",
        "",
    ])


def _floats(tokens: list[str], what: str) -> list[float]:
    try:
        return [float(t) for t in tokens]
    except ValueError:
        raise InputError(f"{what}: expected numbers, got {' '.join(tokens)!r}") from None


def parse_static_transform_args(args: str) -> tuple[np.ndarray, str, str]:
    """Parse static_transform_publisher arguments (ROS 2 flags, or ROS 1 positional with quaternion or
    yaw-pitch-roll) -> (T_parent_child, parent, child)."""
    tokens = shlex.split(args)
    if any(t.startswith("--") for t in tokens):
        vals: dict[str, str] = {}
        for flag, value in zip(tokens[::2], tokens[1::2], strict=False):
            vals[flag.lstrip("-").replace("_", "-")] = value
        t = _floats([vals.get(k, "0") for k in ("x", "y", "z")], "translation")
        if any(k in vals for k in ("qx", "qy", "qz", "qw")):
            R = se3.R_from_quat_xyzw(_floats([vals.get(k, "0" if k != "qw" else "1") for k in
                                              ("qx", "qy", "qz", "qw")], "quaternion"))
        else:
            roll, pitch, yaw = _floats([vals.get(k, "0") for k in ("roll", "pitch", "yaw")], "rpy")
            R = se3.R_from_rpy(roll, pitch, yaw)
        if "frame-id" not in vals or "child-frame-id" not in vals:
            raise InputError("static_transform_publisher arguments lack --frame-id or --child-frame-id")
        return se3.make_T(R, t), vals["frame-id"], vals["child-frame-id"]
    # ROS 1 tf: 'x y z qx qy qz qw frame child period' or 'x y z yaw pitch roll frame child period';
    # tf2_ros (ROS 1) and pre-Humble ROS 2 take the same without the period.
    numeric = 0
    while numeric < len(tokens) and re.fullmatch(r"[-+0-9.eE]+", tokens[numeric]):
        numeric += 1
    if numeric == 7:
        v = _floats(tokens[:7], "x y z qx qy qz qw")
        R = se3.R_from_quat_xyzw(v[3:])
    elif numeric == 6:
        v = _floats(tokens[:6], "x y z yaw pitch roll")
        R = se3.R_from_rpy(v[5], v[4], v[3])  # tf: yaw about Z, pitch about Y, roll about X
    else:
        raise InputError(f"cannot parse static_transform_publisher arguments {args!r}: expected "
                         "'x y z qx qy qz qw parent child [period_ms]'")
    if len(tokens) < numeric + 2:
        raise InputError(f"static_transform_publisher arguments {args!r} lack the parent and child frames")
    return se3.make_T(R, v[:3]), tokens[numeric], tokens[numeric + 1]


def read_ros_tf(text: str, **_: object) -> ReadBack:
    """Read the first static_transform_publisher command (or bare argument line) in ``text``."""
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        m = re.search(r"static_transform_publisher\s+(.*)$", line)
        args = m.group(1) if m else line
        T_parent_child, parent, child = parse_static_transform_args(args)
        return ReadBack(se3.invert(T_parent_child), parent, child)
    raise InputError("no static_transform_publisher command found")


register(Format("ros-tf", "static_transform_publisher commands (ROS 2 Humble+ and ROS 1) and launch snippets",
                "calib_tf.txt", write_ros_tf, read_ros_tf,
                {**_FRAME_OPTIONS, "ros": "both | 1 | 2: print only that ROS version's command line",
                 "period_ms": "ROS 1 tf publisher period in ms (default 100)"}))


# ----------------------------------------------------------------------------------------------- urdf


def _origin(T: np.ndarray) -> str:
    xyz = " ".join(num(v) for v in T[:3, 3])
    rpy = " ".join(num(v) for v in se3.rpy_from_R(T[:3, :3]))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def write_urdf(result: CalibrationResult, **options: object) -> str:
    """A URDF with the fixed joint LiDAR -> camera optical frame (origin = T_lidar_cam, rpy = URDF
    fixed-axis XYZ, R = Rz(yaw) Ry(pitch) Rx(roll)).

    Option camera_link=NAME instead writes LiDAR -> NAME (camera body frame, x forward) and the standard
    NAME -> optical joint with rpy (-pi/2, 0, -pi/2), as ROS camera descriptions do. Options parent_frame,
    child_frame (optical), robot_name.
    """
    parent = opt_str(options, "parent_frame", lidar_frame(result))
    optical = opt_str(options, "child_frame", camera_frame(result))
    body = opt_str(options, "camera_link", "")
    robot = opt_str(options, "robot_name", "calib_extrinsics")
    T_lidar_optical = result.T_lidar_cam
    links = [parent, body, optical] if body else [parent, optical]
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- calib extrinsic (calib_version 1, created {result.created}, verdict {result.verdict}).",
        "     Joint origin = pose of the child in the parent (T_parent_child); rpy is URDF fixed-axis XYZ.",
        "     Paste the joint(s) into your robot description; the links are here so the file parses alone. -->",
        f'<robot name="{robot}">',
        *[f'  <link name="{name}"/>' for name in links],
    ]
    if body:
        # T_lidar_body = T_lidar_optical @ T_optical_body; the body->optical joint is the fixed camera rotation.
        T_lidar_body = T_lidar_optical @ se3.T_OPTICAL_FROM_BODY
        lines += [
            f'  <joint name="{parent}_to_{body}" type="fixed">',
            f'    <parent link="{parent}"/>', f'    <child link="{body}"/>', f"    {_origin(T_lidar_body)}",
            "  </joint>",
            "  <!-- camera body frame (x forward, y left, z up) -> optical frame (x right, y down, z forward) -->",
            f'  <joint name="{body}_to_{optical}" type="fixed">',
            f'    <parent link="{body}"/>', f'    <child link="{optical}"/>',
            f"    {_origin(se3.invert(se3.T_OPTICAL_FROM_BODY))}",
            "  </joint>",
        ]
    else:
        lines += [
            f'  <joint name="{parent}_to_{optical}" type="fixed">',
            f'    <parent link="{parent}"/>', f'    <child link="{optical}"/>', f"    {_origin(T_lidar_optical)}",
            "  </joint>",
        ]
    lines += ["</robot>", ""]
    return "\n".join(lines)


def _joint_T(joint: ET.Element) -> np.ndarray:
    origin = joint.find("origin")
    xyz = [0.0, 0.0, 0.0]
    rpy = [0.0, 0.0, 0.0]
    if origin is not None:
        xyz = _floats(origin.get("xyz", "0 0 0").split(), "origin xyz")
        rpy = _floats(origin.get("rpy", "0 0 0").split(), "origin rpy")
    if len(xyz) != 3 or len(rpy) != 3:
        raise InputError("URDF <origin> needs three xyz and three rpy values")
    return se3.make_T(se3.R_from_rpy(*rpy), xyz)


def read_urdf(text: str, parent_frame: str | None = None, child_frame: str | None = None,
              **_: object) -> ReadBack:
    """Compose the fixed joints from ``parent_frame`` down to ``child_frame`` (defaults: the root link and
    the deepest leaf) -> T_cam_lidar. A bare <joint> element is accepted too."""
    try:
        root = ET.fromstring(text.strip())
    except ET.ParseError as err:
        raise InputError(f"not valid URDF/XML: {err}") from err
    joints = [root] if root.tag == "joint" else root.findall("joint")
    if not joints:
        raise InputError("no <joint> in the URDF")
    by_child: dict[str, tuple[str, np.ndarray]] = {}
    for j in joints:
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None:
            raise InputError(f"joint {j.get('name')!r} lacks <parent> or <child>")
        by_child[c.get("link", "")] = (p.get("link", ""), _joint_T(j))
    parents = {p for p, _ in by_child.values()}
    roots = parents - set(by_child)
    child = child_frame or next(c for c in by_child if c not in parents)
    top = parent_frame or (sorted(roots)[0] if roots else "")
    T = np.eye(4)
    link = child
    while link != top:
        if link not in by_child:
            raise InputError(f"no chain of joints from {top!r} to {child!r} in the URDF")
        p, T_p_link = by_child[link]
        T = T_p_link @ T
        link = p
    return ReadBack(se3.invert(T), top, child)


register(Format("urdf", "URDF fixed joint(s): LiDAR -> camera optical (optionally via camera_link)",
                "calib_extrinsics.urdf", write_urdf, read_urdf,
                {**_FRAME_OPTIONS, "camera_link": "also write LiDAR -> camera_link -> optical (body frame name)",
                 "robot_name": "name of the <robot> element (default calib_extrinsics)"}))
