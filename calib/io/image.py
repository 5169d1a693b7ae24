"""sensor_msgs/Image and CompressedImage -> calib.types.Image (RGB uint8, (H, W, 3)).

Raw encodings: rgb8, bgr8, rgba8, bgra8, mono8/8UC1, mono16/16UC1, 8UC3 (taken as bgr8, as cv_bridge
does), bayer_{rggb,bggr,gbrg,grbg}8, yuv422/uyvy (U Y0 V Y1) and yuyv/yuv422_yuy2 (Y0 U Y1 V), BT.601 video range as OpenCV converts it. ``step``
(bytes per row, with padding) is respected. Compressed: anything cv2.imdecode reads (jpeg, png).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from calib.errors import LogError
from calib.io.pointcloud import _stamp_ns
from calib.types import Image

# OpenCV >= 4.x/5 spells Bayer codes by the sensor's top-left 2x2 (RGGB = R at (0, 0)); older builds named
# them by the second row (BayerBG == RGGB). The legacy names stay as the fallback.
_BAYER = {
    "bayer_rggb8": ("COLOR_BayerRGGB2RGB", "COLOR_BayerBG2RGB"),
    "bayer_bggr8": ("COLOR_BayerBGGR2RGB", "COLOR_BayerRG2RGB"),
    "bayer_gbrg8": ("COLOR_BayerGBRG2RGB", "COLOR_BayerGR2RGB"),
    "bayer_grbg8": ("COLOR_BayerGRBG2RGB", "COLOR_BayerGB2RGB"),
}
_CHANNELS = {"rgb8": 3, "bgr8": 3, "8UC3": 3, "rgba8": 4, "bgra8": 4, "8UC4": 4, "mono8": 1, "8UC1": 1}
_YUV = {"yuv422": cv2.COLOR_YUV2RGB_UYVY, "uyvy": cv2.COLOR_YUV2RGB_UYVY,
        "yuyv": cv2.COLOR_YUV2RGB_YUYV, "yuv422_yuy2": cv2.COLOR_YUV2RGB_YUYV}
SUPPORTED_ENCODINGS = tuple(_CHANNELS) + ("mono16", "16UC1") + tuple(_BAYER) + tuple(_YUV)


def _rows(data: Any, height: int, step: int, row_bytes: int, encoding: str) -> np.ndarray:
    """(H, row_bytes) uint8 view of the pixel rows, dropping the padding at the end of each row."""
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data.view(np.uint8).reshape(-1)
    step = step or row_bytes
    if step < row_bytes or buf.size < (height - 1) * step + row_bytes:
        raise LogError(f"{encoding} image has {buf.size} bytes for {height} rows of step {step}: the message is truncated")
    if buf.size < height * step:
        buf = np.concatenate([buf, np.zeros(height * step - buf.size, np.uint8)])
    return buf[: height * step].reshape(height, step)[:, :row_bytes]


def mono16_to_8(mono: np.ndarray) -> np.ndarray:
    """Scale a 16-bit image to 8 bits by its 99.9th percentile, so 10/12-bit sensors are not near-black."""
    top = float(np.percentile(mono, 99.9)) if mono.size else 0.0
    scale = 255.0 / top if top > 0 else 0.0
    return np.clip(mono.astype(np.float32) * scale + 0.5, 0, 255).astype(np.uint8)


def raw_to_rgb(data: Any, height: int, width: int, encoding: str, step: int = 0, is_bigendian: bool = False) -> np.ndarray:
    """Pixels of a raw sensor_msgs/Image as (H, W, 3) uint8 RGB. Raises LogError on unknown encodings."""
    enc = encoding.strip()
    if enc in _CHANNELS:
        c = _CHANNELS[enc]
        px = _rows(data, height, step, width * c, enc).reshape(height, width, c)
        if c == 1:
            return np.repeat(px, 3, axis=2)
        if enc == "rgb8":
            return np.ascontiguousarray(px)
        code = {"bgr8": cv2.COLOR_BGR2RGB, "8UC3": cv2.COLOR_BGR2RGB, "rgba8": cv2.COLOR_RGBA2RGB}.get(enc, cv2.COLOR_BGRA2RGB)
        return cv2.cvtColor(np.ascontiguousarray(px), code)
    if enc in ("mono16", "16UC1"):
        rows = _rows(data, height, step, width * 2, enc)
        mono = np.ascontiguousarray(rows).view(">u2" if is_bigendian else "<u2").reshape(height, width)
        return np.repeat(mono16_to_8(mono)[:, :, None], 3, axis=2)
    if enc in _BAYER:
        new, old = _BAYER[enc]
        code = getattr(cv2, new, None) or getattr(cv2, old)
        return cv2.cvtColor(np.ascontiguousarray(_rows(data, height, step, width, enc)), code)
    if enc in _YUV:
        px = np.ascontiguousarray(_rows(data, height, step, width * 2, enc)).reshape(height, width, 2)
        return cv2.cvtColor(px, _YUV[enc])
    raise LogError(f"image encoding {encoding!r} is not supported: use one of {', '.join(SUPPORTED_ENCODINGS)}")


def decode_image(msg: Any) -> Image:
    """sensor_msgs/Image (rosbags, mcap-ros1 or mcap-ros2 object) -> Image."""
    pixels = raw_to_rgb(msg.data, int(msg.height), int(msg.width), str(msg.encoding), int(msg.step), bool(msg.is_bigendian))
    return Image(pixels=pixels, stamp_ns=_stamp_ns(msg.header), frame_id=str(msg.header.frame_id))


def decode_compressed_image(msg: Any) -> Image:
    """sensor_msgs/CompressedImage (jpeg, png) -> Image. Raises LogError when OpenCV cannot decode it."""
    buf = np.frombuffer(msg.data, dtype=np.uint8) if not isinstance(msg.data, np.ndarray) else msg.data
    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if bgr is None:
        raise LogError(f"cannot decode CompressedImage with format {msg.format!r}: only jpeg and png are supported")
    return Image(pixels=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), stamp_ns=_stamp_ns(msg.header), frame_id=str(msg.header.frame_id))
