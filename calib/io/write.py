"""Write real logs from calib Frames (tests, the synthetic world, sample_logs).

Every format goes through its own real library: rosbags' rosbag1/rosbag2 writers (sqlite3 and mcap
storage), mcap-ros2-support's writer for bare CDR MCAP and mcap-ros1-support's writer for bare ROS1 MCAP.
Messages are built as rosbags typestore objects (ROS1 Noetic or ROS2 Humble definitions) and written one
at a time: nothing holds more than the current frame.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from calib.errors import OutputError
from calib.io.log import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, POINTCLOUD2, TF_MESSAGE, camera_info_topic
from calib.types import CameraModel, Frame, PointCloud

FORMATS = ("mcap-ros2", "mcap-ros1", "ros1-bag", "ros2-db3", "ros2-mcap")
_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "jpeg", "png")
_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32


def typestore_for(fmt: str) -> Any:
    """rosbags typestore for a format: ROS1 Noetic (+ tf2_msgs/TFMessage, missing there) or ROS2 Humble."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if fmt in ("ros1-bag", "mcap-ros1"):
        ts = get_typestore(Stores.ROS1_NOETIC)
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE))
        return ts
    return get_typestore(Stores.ROS2_HUMBLE)


def _to_dict(obj: Any) -> Any:
    """rosbags message object -> plain dict for mcap-ros2's encoder (uint8 arrays as bytes)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.name != "__msgtype__"}
    if isinstance(obj, np.ndarray):
        return obj.tobytes() if obj.dtype == np.uint8 else obj.tolist()
    if isinstance(obj, list):
        return [_to_dict(x) for x in obj]
    return obj


class LogWriter:
    """One output log; ``write(topic, msgtype, log_time_ns, msg)`` with ``msg`` a ``self.ts`` object."""

    def __init__(self, path: str | Path, fmt: str, chunk_size: int | None = None, compression: str | None = None) -> None:
        if fmt not in FORMATS:
            raise OutputError(f"unknown log format {fmt!r}: use one of {FORMATS}")
        self.path, self.fmt, self.ts = Path(path), fmt, typestore_for(fmt)
        if self.path.exists():
            raise OutputError(f"{self.path} exists already: remove it or choose another path")
        self.is_ros1 = fmt in ("ros1-bag", "mcap-ros1")
        self._conns: dict[str, Any] = {}
        if fmt == "ros1-bag":
            from rosbags.rosbag1 import Writer

            self._w = Writer(self.path)
            self._w.open()
        elif fmt in ("ros2-db3", "ros2-mcap"):
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.SQLITE3 if fmt == "ros2-db3" else StoragePlugin.MCAP
            self._w = Writer(self.path, version=9, storage_plugin=plugin)
            self._w.open()
        else:
            from mcap.writer import CompressionType

            # chunk_size / compression (zstd, lz4, none): only bare MCAP's writers take them (tests of
            # chunk-indexed reads want many small chunks)
            kw: dict[str, Any] = {} if chunk_size is None else {"chunk_size": int(chunk_size)}
            if compression is not None:
                kw["compression"] = CompressionType[compression.upper()]
            self._file = self.path.open("wb")
            if fmt == "mcap-ros2":
                from mcap_ros2.writer import Writer as Ros2Writer

                self._w = Ros2Writer(self._file, **kw)
            else:
                from mcap_ros1.writer import Writer as Ros1Writer

                self._w = Ros1Writer(self._file, **kw)

    def header(self, stamp_ns: int, frame_id: str, seq: int = 0) -> Any:
        Time = self.ts.types["builtin_interfaces/msg/Time"]
        Header = self.ts.types["std_msgs/msg/Header"]
        stamp = Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))
        return Header(seq=seq, stamp=stamp, frame_id=frame_id) if self.is_ros1 else Header(stamp=stamp, frame_id=frame_id)

    def write(self, topic: str, msgtype: str, log_time_ns: int, msg: Any) -> None:
        conn = self._conns.get(topic)
        if self.fmt in ("ros1-bag", "ros2-db3", "ros2-mcap"):
            if conn is None:
                conn = self._conns[topic] = self._w.add_connection(topic, msgtype, typestore=self.ts)
            data = self.ts.serialize_ros1(msg, msgtype) if self.is_ros1 else self.ts.serialize_cdr(msg, msgtype)
            self._w.write(conn, int(log_time_ns), data)
        elif self.fmt == "mcap-ros2":
            if conn is None:
                msgdef, _ = self.ts.generate_msgdef(msgtype, ros_version=2)
                conn = self._conns[topic] = self._w.register_msgdef(msgtype, msgdef)
            self._w.write_message(topic, conn, _to_dict(msg), log_time=int(log_time_ns), publish_time=int(log_time_ns))
        else:
            if conn is None:  # mcap-ros1's writer wants a genpy-like class: _type, _full_text, serialize()
                msgdef, _ = self.ts.generate_msgdef(msgtype, ros_version=1)
                ros1_name = msgtype.replace("/msg/", "/")
                conn = self._conns[topic] = type("Ros1Msg", (), {"_type": ros1_name, "_full_text": msgdef})
            wrapped = conn()
            payload = bytes(self.ts.serialize_ros1(msg, msgtype))
            wrapped.serialize = lambda buf, payload=payload: buf.write(payload)
            self._w.write_message(topic, wrapped, log_time=int(log_time_ns), publish_time=int(log_time_ns))

    def close(self) -> None:
        if self.fmt in ("mcap-ros2", "mcap-ros1"):
            self._w.finish()
            self._file.close()
        else:
            self._w.close()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- message builders -------------------------------------------------------------------------
    def pointcloud2(self, cloud: PointCloud) -> Any:
        """PointCloud2 with float32 x, y, z, intensity (zeros when absent) and t (seconds) when time_s is set."""
        names = ["x", "y", "z", "intensity"] + (["t"] if cloud.time_s is not None else [])
        arr = np.zeros(len(cloud), dtype=[(n, "<f4") for n in names])
        xyz = np.asarray(cloud.xyz, dtype=np.float32)
        arr["x"], arr["y"], arr["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        if cloud.intensity is not None:
            arr["intensity"] = cloud.intensity
        if cloud.time_s is not None:
            arr["t"] = cloud.time_s
        PointField = self.ts.types["sensor_msgs/msg/PointField"]
        fields = [PointField(name=n, offset=4 * i, datatype=_FLOAT32, count=1) for i, n in enumerate(names)]
        return self.ts.types[POINTCLOUD2](
            header=self.header(cloud.stamp_ns, cloud.frame_id), height=1, width=len(cloud), fields=fields,
            is_bigendian=False, point_step=arr.itemsize, row_step=arr.itemsize * len(cloud),
            data=np.frombuffer(arr.tobytes(), dtype=np.uint8), is_dense=True,
        )

    def image(self, pixels: np.ndarray, stamp_ns: int, frame_id: str, encoding: str, row_padding: int = 0) -> tuple[str, Any]:
        """(msgtype, message) for RGB pixels (H, W, 3) uint8 in ``encoding`` (raw or jpeg/png)."""
        if encoding not in _ENCODINGS:
            raise OutputError(f"cannot write image encoding {encoding!r}: use one of {_ENCODINGS}")
        header = self.header(stamp_ns, frame_id)
        if encoding in ("jpeg", "png"):
            ok, buf = cv2.imencode("." + ("jpg" if encoding == "jpeg" else "png"), cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR))
            if not ok:
                raise OutputError(f"OpenCV cannot encode a {pixels.shape} image as {encoding}")
            msg = self.ts.types[COMPRESSED_IMAGE](header=header, format=f"bgr8; {encoding} compressed bgr8",
                                                   data=buf.reshape(-1).astype(np.uint8))
            return COMPRESSED_IMAGE, msg
        conv = {"rgb8": None, "bgr8": cv2.COLOR_RGB2BGR, "rgba8": cv2.COLOR_RGB2RGBA, "bgra8": cv2.COLOR_RGB2BGRA,
                "mono8": cv2.COLOR_RGB2GRAY, "mono16": cv2.COLOR_RGB2GRAY}[encoding]
        px = pixels if conv is None else cv2.cvtColor(pixels, conv)
        if encoding == "mono16":
            px = px.astype("<u2") * 257  # full 16-bit range: 255 -> 65535
        h, w = px.shape[:2]
        rows = px.reshape(h, -1).view(np.uint8)
        if row_padding:
            rows = np.concatenate([rows, np.zeros((h, row_padding), np.uint8)], axis=1)
        msg = self.ts.types[IMAGE](header=header, height=h, width=w, encoding=encoding, is_bigendian=False,
                                   step=rows.shape[1], data=np.ascontiguousarray(rows).reshape(-1))
        return IMAGE, msg

    def camera_info(self, camera: CameraModel, stamp_ns: int, frame_id: str) -> Any:
        """CameraInfo (ROS1 K/D/R/P or ROS2 k/d/r/p) with P = [K | 0]."""
        K = np.asarray(camera.K, dtype=np.float64)
        P = np.hstack([K, np.zeros((3, 1))]).reshape(-1)
        model = "" if camera.distortion_model == "none" else camera.distortion_model
        roi = self.ts.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        mats = {"D": np.asarray(camera.D, np.float64), "K": K.reshape(-1), "R": np.eye(3).reshape(-1), "P": P}
        if not self.is_ros1:
            mats = {k.lower(): v for k, v in mats.items()}
        return self.ts.types[CAMERA_INFO](header=self.header(stamp_ns, frame_id), height=camera.height, width=camera.width,
                                          distortion_model=model, binning_x=0, binning_y=0, roi=roi, **mats)

    def tf_message(self, transforms: dict[tuple[str, str], np.ndarray], stamp_ns: int) -> Any:
        """TFMessage with one TransformStamped per (parent, child): T_parent_child."""
        from calib.geometry.se3 import quat_xyzw_from_R

        t = self.ts.types
        out = []
        for (parent, child), T in transforms.items():
            T = np.asarray(T, dtype=np.float64)
            q = quat_xyzw_from_R(T[:3, :3])
            tr = t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                rotation=t["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
            out.append(t["geometry_msgs/msg/TransformStamped"](header=self.header(stamp_ns, parent), child_frame_id=child,
                                                               transform=tr))
        return t[TF_MESSAGE](transforms=out)


def write_log(
    path: str | Path,
    frames: Iterable[Frame],
    fmt: str,
    camera_topic: str = "/camera/image_raw",
    lidar_topic: str = "/lidar/points",
    image_encoding: str = "rgb8",
    static_tf: dict[tuple[str, str], np.ndarray] | None = None,
    write_camera_info: bool = True,
    camera_delay_ns: int = 0,
    lidar_delay_ns: int = 0,
    row_padding: int = 0,
    chunk_size: int | None = None,
    compression: str | None = None,
) -> Path:
    """Write Frames to a real log in ``fmt`` (one of FORMATS), streaming.

    Each Frame's ``camera_topic`` / ``lidar_topic`` overrides the defaults (several cameras in one log);
    a scan shared by several frames (same LiDAR topic and stamp) is written once. Header stamps are the
    Frame stamps; log (receive) time = stamp + the sensor's delay. CameraInfo goes to ``<ns>/camera_info``
    next to each image, static_tf ``{(parent, child): T_parent_child}`` to /tf_static before the first frame.
    Returns the path. ``fmt="ros2-db3"``/``"ros2-mcap"`` write a bag folder. ``chunk_size`` / ``compression``
    (``zstd``, ``lz4``, ``none``) go to the bare MCAP writers (``mcap-ros2``, ``mcap-ros1``) only.
    """
    written_scans: set[tuple[str, int]] = set()
    with LogWriter(path, fmt, chunk_size, compression) as w:
        first = True
        for frame in frames:
            if first and static_tf:
                stamp = min(frame.cloud.stamp_ns, frame.image.stamp_ns)
                w.write("/tf_static", TF_MESSAGE, stamp, w.tf_message(static_tf, stamp))
            first = False
            ltopic = frame.lidar_topic or lidar_topic
            key = (ltopic, int(frame.cloud.stamp_ns))
            if key not in written_scans:
                written_scans.add(key)
                w.write(ltopic, POINTCLOUD2, frame.cloud.stamp_ns + lidar_delay_ns, w.pointcloud2(frame.cloud))
            ctopic = frame.camera_topic or camera_topic
            img = frame.image
            msgtype, msg = w.image(img.pixels, img.stamp_ns, img.frame_id, image_encoding, row_padding)
            w.write(ctopic, msgtype, img.stamp_ns + camera_delay_ns, msg)
            if write_camera_info:
                w.write(camera_info_topic(ctopic), CAMERA_INFO, img.stamp_ns + camera_delay_ns,
                        w.camera_info(frame.camera, img.stamp_ns, img.frame_id))
    return Path(path)
