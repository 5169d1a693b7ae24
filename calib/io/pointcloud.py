"""sensor_msgs/PointCloud2 -> calib.types.PointCloud, for any field layout, vectorized.

One structured numpy dtype is built from the message's fields (names, offsets, datatypes, counts,
endianness, itemsize = point_step) and the buffer is viewed through it: no Python loop over points.
Row padding (``row_step > width * point_step``) and organized clouds (``height > 1``) are handled by
viewing rows first. Points with a non-finite coordinate are dropped.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from calib.errors import LogError
from calib.types import PointCloud

# sensor_msgs/PointField datatype codes.
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
INTENSITY_NAMES = ("intensity", "reflectivity", "signal", "i")
RING_NAMES = ("ring", "line", "laser_id")  # Velodyne / Ouster / Hesai ring, Livox line, some drivers
TIME_NAMES = ("t", "time", "timestamp", "offset_time", "time_offset")


def _stamp_ns(header: Any) -> int:
    stamp = header.stamp
    sec = getattr(stamp, "sec", None)
    if sec is None:  # ROS1 (genpy): secs/nsecs; rosbags keeps sec/nanosec for both
        return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)
    return int(sec) * 1_000_000_000 + int(stamp.nanosec)


def _field_time_seconds(values: np.ndarray, stamp_ns: int) -> np.ndarray:
    """Per-point time field -> seconds relative to the header stamp.

    Integer fields are nanoseconds (Ouster ``t`` uint32, Livox ``offset_time``); float fields are seconds
    (Velodyne ``time``). Absolute stamps (Hesai ``timestamp`` as epoch seconds or ns) are made relative.
    """
    if values.dtype.kind in "iu":
        v = values.astype(np.int64)
        if v.size and int(np.abs(v).max()) > 10**15:  # absolute epoch ns
            v = v - stamp_ns
        return (v * 1e-9).astype(np.float32)
    v = values.astype(np.float64)
    if v.size and float(np.abs(v).max()) > 1e6:  # absolute epoch seconds
        v = v - stamp_ns * 1e-9
    return v.astype(np.float32)


def build_dtype(fields: list[tuple[str, int, int, int]], point_step: int, is_bigendian: bool) -> np.dtype:
    """Structured dtype for PointCloud2 fields ``(name, offset, datatype, count)`` with itemsize point_step."""
    order = ">" if is_bigendian else "<"
    names, formats, offsets = [], [], []
    for name, offset, datatype, count in fields:
        if datatype not in _DATATYPES:
            raise LogError(f"PointCloud2 field {name!r} has unknown datatype {datatype}: the message is corrupt")
        if name in names or not name:
            continue  # duplicate names (some drivers emit padding fields named "") cannot be viewed twice
        base = np.dtype(order + _DATATYPES[datatype])
        names.append(name)
        formats.append(base if count <= 1 else (base, (count,)))
        offsets.append(offset)
    try:
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    except ValueError as err:
        raise LogError(f"PointCloud2 fields do not fit point_step {point_step} ({err}): the message is corrupt") from err


def decode_fields(
    fields: list[tuple[str, int, int, int]],
    data: bytes | memoryview | np.ndarray,
    width: int,
    height: int,
    point_step: int,
    row_step: int,
    is_bigendian: bool,
) -> np.ndarray:
    """View a PointCloud2 buffer as a structured array of shape (height * width,)."""
    dtype = build_dtype(fields, point_step, is_bigendian)
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data.view(np.uint8).reshape(-1)
    row_bytes = width * point_step
    need = max(height - 1, 0) * row_step + row_bytes
    if buf.size < need or row_step < row_bytes:
        raise LogError(f"PointCloud2 data has {buf.size} bytes, expected {need}: the message is truncated")
    if row_step == row_bytes or height <= 1:
        return buf[: height * row_bytes].view(dtype)
    if buf.size < height * row_step:  # the last row's padding may be missing
        buf = np.concatenate([buf, np.zeros(height * row_step - buf.size, np.uint8)])
    rows = buf[: height * row_step].reshape(height, row_step)[:, :row_bytes]
    return np.ascontiguousarray(rows).reshape(-1).view(dtype)


def finite_rows(xyz: np.ndarray) -> np.ndarray:
    """(N,) bool: rows of an (N, 3) array whose three values are finite; ``np.isfinite(xyz).all(axis=1)``,
    which reduces each short row on its own (9.5 against 0.3 ms on a 120k-point scan)."""
    return np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])


def decode_pointcloud2(msg: Any, xyz_only: bool = False) -> PointCloud:
    """Decode a PointCloud2 (rosbags, mcap-ros1 or mcap-ros2 object) into a PointCloud.

    xyz (N, 3) float32 finite; intensity from the first of INTENSITY_NAMES present; time_s from the first of
    TIME_NAMES present (seconds relative to header.stamp); ring from the first of RING_NAMES. Raises LogError
    without x, y, z. ``xyz_only``: the points and stamp alone (intensity, time_s and ring None), for a scan
    only registered against (a frame's neighbouring scan).
    """
    fields = [(f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields]
    names = {f[0] for f in fields}
    if not {"x", "y", "z"} <= names:
        raise LogError(f"PointCloud2 has fields {sorted(names)} without x, y, z: pass a topic with 3D points")
    arr = decode_fields(
        fields, msg.data, int(msg.width), int(msg.height), int(msg.point_step), int(msg.row_step), bool(msg.is_bigendian)
    )
    xyz = np.stack([arr["x"], arr["y"], arr["z"]], axis=1).astype(np.float32)
    keep = finite_rows(xyz)
    stamp_ns = _stamp_ns(msg.header)
    intensity = time_s = None
    extra = set() if xyz_only else names  # the fields decoded beside x, y, z
    for name in INTENSITY_NAMES:
        if name in extra:
            intensity = arr[name][keep].astype(np.float32)
            break
    for name in TIME_NAMES:
        if name in extra:
            time_s = _field_time_seconds(arr[name][keep], stamp_ns)
            break
    ring = next((arr[name][keep].astype(np.int16) for name in RING_NAMES if name in extra), None)
    return PointCloud(
        xyz=np.ascontiguousarray(xyz[keep]), intensity=intensity, time_s=time_s, stamp_ns=stamp_ns,
        frame_id=str(msg.header.frame_id), ring=ring,
    )
