"""PointCloud2 decoding of hand-built odd layouts, written into real logs and read back."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import LogError
from calib.io import LogWriter, open_log
from calib.io.pointcloud import decode_pointcloud2

STAMP = 1_700_000_000_123_456_789
DT = {np.dtype("int8"): 1, np.dtype("uint8"): 2, np.dtype("int16"): 3, np.dtype("uint16"): 4, np.dtype("int32"): 5,
      np.dtype("uint32"): 6, np.dtype("float32"): 7, np.dtype("float64"): 8}


def _write_and_read(tmp_path, fmt, arr: np.ndarray, height=1, row_pad=0, bigendian=False):
    """Write ``arr`` (structured, with explicit offsets/itemsize) as one PointCloud2 and decode it from the log."""
    name = {"ros1-bag": "pc.bag", "ros2-db3": "pc_db3", "mcap-ros1": "pc.mcap", "mcap-ros2": "pc.mcap"}[fmt]
    width = arr.size // height
    step = arr.dtype.itemsize
    rows = arr.reshape(height, width).view(np.uint8).reshape(height, width * step)
    if row_pad:
        rows = np.concatenate([rows, np.full((height, row_pad), 0xAB, np.uint8)], axis=1)
    with LogWriter(tmp_path / name, fmt) as w:
        PF = w.ts.types["sensor_msgs/msg/PointField"]
        fields = []
        for fname in arr.dtype.names:
            ftype, off = arr.dtype.fields[fname][:2]
            base, count = (ftype.subdtype[0], ftype.shape[0]) if ftype.subdtype else (ftype, 1)
            fields.append(PF(name=fname, offset=off, datatype=DT[base.newbyteorder("=")], count=count))
        msg = w.ts.types["sensor_msgs/msg/PointCloud2"](
            header=w.header(STAMP, "os_lidar"), height=height, width=width, fields=fields, is_bigendian=bigendian,
            point_step=step, row_step=rows.shape[1], data=np.ascontiguousarray(rows).reshape(-1), is_dense=False)
        w.write("/points", "sensor_msgs/msg/PointCloud2", STAMP, msg)
    with open_log(tmp_path / name) as log:
        (topic, _t, raw), = list(log.raw_messages(["/points"]))
        return decode_pointcloud2(log.decode(topic, raw))


def _xyz(n, seed=0):
    return np.random.default_rng(seed).normal(size=(n, 3)) * 20


@pytest.mark.parametrize("fmt", ["ros2-db3", "ros1-bag"])
def test_ouster_layout_padding_uint32_t_uint16_ring(tmp_path, fmt):
    # Ouster os_cloud: x y z (pad) intensity t(uint32 ns) reflectivity ring(uint16) ... point_step 48
    dt = np.dtype({"names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range"],
                   "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u2", "<u4"],
                   "offsets": [0, 4, 8, 16, 20, 24, 26, 28, 32], "itemsize": 48})
    arr = np.zeros(100, dt)
    xyz = _xyz(100)
    arr["x"], arr["y"], arr["z"] = xyz.T
    arr["intensity"] = np.arange(100) * 2.5
    arr["t"] = np.arange(100) * 1_000_000  # ns since the scan start
    arr["ring"] = np.arange(100) % 64
    pc = _write_and_read(tmp_path, fmt, arr)
    np.testing.assert_array_equal(pc.xyz, xyz.astype(np.float32))
    np.testing.assert_array_equal(pc.intensity, (np.arange(100) * 2.5).astype(np.float32))
    np.testing.assert_allclose(pc.time_s, np.arange(100) * 1e-3, rtol=1e-6)
    np.testing.assert_array_equal(pc.ring, np.arange(100) % 64)
    assert pc.stamp_ns == STAMP and pc.frame_id == "os_lidar"


def test_float64_fields_and_reflectivity_name(tmp_path):
    dt = np.dtype({"names": ["x", "y", "z", "reflectivity"], "formats": ["<f8", "<f8", "<f8", "<u1"],
                   "offsets": [0, 8, 16, 24], "itemsize": 32})
    arr = np.zeros(30, dt)
    xyz = _xyz(30, 1)
    arr["x"], arr["y"], arr["z"] = xyz.T
    arr["reflectivity"] = np.arange(30) * 7
    pc = _write_and_read(tmp_path, "mcap-ros2", arr)
    assert pc.xyz.dtype == np.float32
    np.testing.assert_allclose(pc.xyz, xyz, rtol=1e-6)
    np.testing.assert_array_equal(pc.intensity, np.arange(30) * 7.0)
    assert pc.time_s is None and pc.ring is None


def test_big_endian_cloud(tmp_path):
    dt = np.dtype({"names": ["x", "y", "z", "signal", "offset_time"], "formats": [">f4", ">f4", ">f4", ">u2", ">u4"],
                   "offsets": [0, 4, 8, 12, 16], "itemsize": 20})
    arr = np.zeros(40, dt)
    xyz = _xyz(40, 2)
    arr["x"], arr["y"], arr["z"] = xyz.T
    arr["signal"] = np.arange(40) * 100
    arr["offset_time"] = np.arange(40) * 250_000  # Livox: ns
    pc = _write_and_read(tmp_path, "ros1-bag", arr, bigendian=True)
    np.testing.assert_array_equal(pc.xyz, xyz.astype(np.float32))
    np.testing.assert_array_equal(pc.intensity, np.arange(40) * 100.0)
    np.testing.assert_allclose(pc.time_s, np.arange(40) * 250e-6, rtol=1e-6)


def test_organized_cloud_with_nans_and_row_padding(tmp_path):
    dt = np.dtype({"names": ["x", "y", "z", "i", "time"], "formats": ["<f4", "<f4", "<f4", "<f4", "<f4"],
                   "offsets": [0, 4, 8, 12, 16], "itemsize": 20})
    h, w = 4, 16
    arr = np.zeros(h * w, dt)
    xyz = _xyz(h * w, 3).astype(np.float32)
    bad = np.zeros(h * w, bool)
    bad[[3, 17, 40]] = True
    xyz[3, 0] = np.nan
    xyz[17, 2] = np.inf
    xyz[40] = np.nan
    arr["x"], arr["y"], arr["z"] = xyz.T
    arr["i"] = np.arange(h * w)
    arr["time"] = np.linspace(0, 0.1, h * w)  # Velodyne: float seconds
    pc = _write_and_read(tmp_path, "ros2-db3", arr, height=h, row_pad=12)
    assert len(pc) == h * w - 3
    np.testing.assert_array_equal(pc.xyz, xyz[~bad])
    np.testing.assert_array_equal(pc.intensity, np.arange(h * w)[~bad].astype(np.float32))
    np.testing.assert_array_equal(pc.time_s, np.linspace(0, 0.1, h * w).astype(np.float32)[~bad])


def test_absolute_timestamp_field_made_relative(tmp_path):
    dt = np.dtype({"names": ["x", "y", "z", "intensity", "timestamp"], "formats": ["<f4", "<f4", "<f4", "<u1", "<f8"],
                   "offsets": [0, 4, 8, 12, 16], "itemsize": 24})
    arr = np.zeros(10, dt)
    arr["x"] = np.arange(10)
    arr["timestamp"] = STAMP * 1e-9 + np.arange(10) * 0.01  # Hesai: absolute epoch seconds
    pc = _write_and_read(tmp_path, "mcap-ros1", arr)
    np.testing.assert_allclose(pc.time_s, np.arange(10) * 0.01, atol=1e-5)


def test_cloud_without_xyz_is_a_clear_error(tmp_path):
    dt = np.dtype({"names": ["range", "intensity"], "formats": ["<f4", "<f4"], "offsets": [0, 4], "itemsize": 8})
    with pytest.raises(LogError, match="without x, y, z"):
        _write_and_read(tmp_path, "ros2-db3", np.zeros(5, dt))
