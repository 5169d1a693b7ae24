"""Every image encoding, built by hand from known RGB, decoded to RGB uint8."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.errors import LogError
from calib.io import LogWriter, open_log
from calib.io.image import decode_compressed_image, decode_image, mono16_to_8, raw_to_rgb

H, W = 24, 32


def _rgb() -> np.ndarray:
    yy, xx = np.mgrid[0:H, 0:W]
    return np.stack([40 + xx * 5, 60 + yy * 6, 200 - xx * 3 - yy * 2], axis=2).astype(np.uint8)


def _padded(rows: np.ndarray, pad: int) -> bytes:
    rows = rows.reshape(rows.shape[0], -1)
    return np.concatenate([rows, np.full((rows.shape[0], pad), 7, np.uint8)], axis=1).tobytes()


@pytest.mark.parametrize("encoding,build", [
    ("rgb8", lambda p: p),
    ("bgr8", lambda p: p[..., ::-1]),
    ("8UC3", lambda p: p[..., ::-1]),
    ("rgba8", lambda p: np.dstack([p, np.full((H, W), 255, np.uint8)])),
    ("bgra8", lambda p: np.dstack([p[..., ::-1], np.full((H, W), 9, np.uint8)])),
])
@pytest.mark.parametrize("pad", [0, 5])
def test_color_encodings_with_step(encoding, build, pad):
    px = _rgb()
    packed = np.ascontiguousarray(build(px))
    step = W * packed.shape[2] + pad
    out = raw_to_rgb(_padded(packed, pad), H, W, encoding, step)
    np.testing.assert_array_equal(out, px)


def test_mono8_replicated():
    gray = _rgb()[..., 1]
    out = raw_to_rgb(_padded(gray, 3), H, W, "mono8", W + 3)
    assert out.shape == (H, W, 3)
    for c in range(3):
        np.testing.assert_array_equal(out[..., c], gray)


@pytest.mark.parametrize("bigendian", [False, True])
def test_mono16_scaled_to_8_bits(bigendian):
    # a 12-bit sensor: values up to 4095 must use the full 8-bit range, not stay near black
    vals = (np.arange(H * W).reshape(H, W) * 4095 // (H * W - 1)).astype(np.uint16)
    data = vals.astype(">u2" if bigendian else "<u2").tobytes()
    out = raw_to_rgb(data, H, W, "mono16", W * 2, is_bigendian=bigendian)
    assert out[..., 0].max() >= 250 and out[0, 0, 0] == 0
    assert np.all(np.diff(out[..., 0].reshape(-1).astype(int)) >= 0)  # monotonic
    np.testing.assert_array_equal(out[..., 0], mono16_to_8(vals))


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_patterns(pattern):
    px = _rgb()
    idx = {"r": 0, "g": 1, "b": 2}
    mosaic = np.zeros((H, W), np.uint8)
    for k, (dy, dx) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        mosaic[dy::2, dx::2] = px[dy::2, dx::2, idx[pattern[k]]]
    out = raw_to_rgb(mosaic.tobytes(), H, W, f"bayer_{pattern}8", W)
    inner = (slice(2, -2), slice(2, -2))  # demosaicing is approximate at the border
    err = np.abs(out[inner].astype(int) - px[inner].astype(int))
    assert err.mean() < 3 and err.max() <= 12, (pattern, err.mean(), err.max())


def _yuv_bt601(px):
    """BT.601 video range (Y 16..235), what UVC/usb_cam YUV 4:2:2 cameras emit."""
    r, g, b = (px[..., c].astype(np.float64) for c in range(3))
    y = 16 + (65.481 * r + 128.553 * g + 24.966 * b) / 255
    u = 128 + (-37.797 * r - 74.203 * g + 112.0 * b) / 255
    v = 128 + (112.0 * r - 93.786 * g - 18.214 * b) / 255
    return y, u, v


@pytest.mark.parametrize("encoding", ["yuv422", "uyvy", "yuyv", "yuv422_yuy2"])
def test_yuv422(encoding):
    px = _rgb()
    px[:, 1::2] = px[:, 0::2]  # chroma is shared by pixel pairs: make the truth representable
    y, u, v = _yuv_bt601(px)
    packed = np.zeros((H, W, 2), np.uint8)
    if encoding in ("yuv422", "uyvy"):  # U Y0 V Y1
        packed[:, 0::2, 0], packed[:, 1::2, 0] = u[:, 0::2].round(), v[:, 0::2].round()
    else:  # Y0 U Y1 V
        packed[:, 0::2, 1], packed[:, 1::2, 1] = u[:, 0::2].round(), v[:, 0::2].round()
    packed[..., 1 if encoding in ("yuv422", "uyvy") else 0] = y.round()
    out = raw_to_rgb(packed.tobytes(), H, W, encoding, W * 2)
    err = np.abs(out.astype(int) - px.astype(int))
    assert err.max() <= 4, err.max()


def test_compressed_jpeg_and_png_from_bytes():
    px = _rgb()

    class Msg:
        def __init__(self, ext):
            self.data = cv2.imencode(ext, cv2.cvtColor(px, cv2.COLOR_RGB2BGR))[1].tobytes()
            self.format = ext
            self.header = type("H", (), {"stamp": type("S", (), {"sec": 5, "nanosec": 7})(), "frame_id": "c"})()

    np.testing.assert_array_equal(decode_compressed_image(Msg(".png")).pixels, px)
    jpg = decode_compressed_image(Msg(".jpg"))
    assert jpg.stamp_ns == 5_000_000_007 and np.abs(jpg.pixels.astype(int) - px).mean() < 4


def test_bayer_from_real_logs(tmp_path):
    px = _rgb()
    mosaic = np.zeros((H, W), np.uint8)
    mosaic[0::2, 0::2], mosaic[0::2, 1::2] = px[0::2, 0::2, 0], px[0::2, 1::2, 1]
    mosaic[1::2, 0::2], mosaic[1::2, 1::2] = px[1::2, 0::2, 1], px[1::2, 1::2, 2]
    for fmt, name in [("mcap-ros1", "b.mcap"), ("ros2-db3", "b_db3")]:
        with LogWriter(tmp_path / name, fmt) as w:
            msg = w.ts.types["sensor_msgs/msg/Image"](header=w.header(1, "c"), height=H, width=W, encoding="bayer_rggb8",
                                                      is_bigendian=False, step=W, data=mosaic.reshape(-1))
            w.write("/cam/image_raw", "sensor_msgs/msg/Image", 1, msg)
        with open_log(tmp_path / name) as log:
            (topic, _t, raw), = list(log.raw_messages(["/cam/image_raw"]))
            out = decode_image(log.decode(topic, raw)).pixels
        assert np.abs(out[2:-2, 2:-2].astype(int) - px[2:-2, 2:-2]).mean() < 3


def test_unknown_encoding_and_truncated_data():
    with pytest.raises(LogError, match="not supported"):
        raw_to_rgb(b"\0" * 100, 2, 2, "32FC1", 8)
    with pytest.raises(LogError, match="truncated"):
        raw_to_rgb(b"\0" * 10, H, W, "rgb8", W * 3)
