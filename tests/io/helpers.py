"""Known-truth frames for the io tests (real logs are written from these with calib.io.write)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from calib.types import CameraModel, Frame, Image, PointCloud

T0 = 1_700_000_000_000_000_000  # an epoch stamp, so sec/nanosec splitting is exercised
LIDAR_PERIOD = 100_000_000  # 10 Hz
CAMERA = CameraModel(K=[[120.5, 0, 40.25], [0, 121.0, 29.75], [0, 0, 1]], D=[0.1, -0.02, 0.001, -0.002, 0.003],
                     width=80, height=60, distortion_model="plumb_bob")
EXT = {"mcap-ros2": "log.mcap", "mcap-ros1": "log.mcap", "ros1-bag": "log.bag", "ros2-db3": "bag_db3",
       "ros2-mcap": "bag_mcap"}


def make_frame(i: int, gap_ns: int = 3_000_000, n_points: int = 64, camera_topic: str = "", seed: int = 0,
               size: tuple[int, int] = (60, 80), with_time: bool = True) -> Frame:
    rng = np.random.default_rng(seed * 1000 + i)
    stamp = T0 + i * LIDAR_PERIOD
    cloud = PointCloud(xyz=rng.normal(size=(n_points, 3)).astype(np.float32) * 10,
                       intensity=rng.random(n_points).astype(np.float32) * 255,
                       time_s=(np.linspace(0, 0.099, n_points).astype(np.float32) if with_time else None),
                       stamp_ns=stamp, frame_id="lidar")
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w]
    # smooth content (so jpeg is close) plus a per-frame offset (so frames are distinguishable)
    pixels = np.stack([(xx * 3 + i) % 256, (yy * 4 + 2 * i) % 256, (xx + yy + 3 * i) % 256], axis=2).astype(np.uint8)
    image = Image(pixels=pixels, stamp_ns=stamp + gap_ns, frame_id="cam_optical")
    camera = CAMERA if size == (60, 80) else CameraModel(CAMERA.K, CAMERA.D, w, h, CAMERA.distortion_model)
    return Frame(index=i, cloud=cloud, image=image, camera=camera, gap_ns=gap_ns, camera_topic=camera_topic)


def frames(n: int, **kw) -> Iterator[Frame]:
    for i in range(n):
        yield make_frame(i, **kw)
