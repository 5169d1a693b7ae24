"""Test-set adapters for `calib eval`: ``frames:INDEX``, ``kitti:PATH``, ``nuscenes:PATH``, ``synthetic:N``.

The file readers live in calib/io/datasets.py; the synthetic adapter (the simulator) lives here.
"""

from __future__ import annotations

import numpy as np

from calib.errors import InputError
from calib.io.datasets import (  # noqa: F401  (re-exported for the harness and tests)
    Sample,
    SampleRef,
    calibration_group,
    frames_index,
    kitti_odometry,
    nuscenes,
    read_image_rgb,
    read_kitti_calib,
    read_points,
)
from calib.types import CameraModel

# Held out: calib.train.data seeds its samplers with train_seed * 100 + i for i < 4 size buckets, so a seed
# ending in 50 can never be a training seed.
SYNTHETIC_SEED = 10_050
SYNTHETIC_IMAGE_SIZE = (160, 512)  # (height, width): the simulator's training size, so the network sees its own
SYNTHETIC_VIEWS_PER_SCENE = 4  # a fresh street every 4 samples: a test set of N spans N/4 scenes


def synthetic(count: int, seed: int = SYNTHETIC_SEED, image_size: tuple[int, int] = SYNTHETIC_IMAGE_SIZE
              ) -> list[SampleRef]:
    """``count`` held-out simulator samples (calib.sim.sampler.SimSampler, seed 10 050, never a training
    seed). Every sample has its own rig, so each is its own calibration group."""
    try:
        from calib.sim.sampler import SimSampler
    except ImportError as err:
        raise InputError("synthetic:N needs calib.sim.sampler (the simulator); it is not installed in this "
                         "checkout") from err
    # one render thread: reproducible to the digit and fair to a shared machine
    # LiDAR models and distortions as in training (calib/train/data.py)
    sampler = SimSampler(seed=seed, image_size=image_size, lidar_model="random", distortion=("none", "plumb_bob"),
                         views_per_scene=SYNTHETIC_VIEWS_PER_SCENE, nthreads=1)
    refs = []
    for i in range(int(count)):
        def load(i=i) -> Sample:
            d = sampler.sample(i)
            h, w = d["image"].shape[:2]
            cam = CameraModel(d["K"], d["D"], w, h, d.get("distortion_model", "plumb_bob"))
            T = np.asarray(d["T_cam_lidar"], dtype=np.float64)
            return Sample(f"synthetic/{seed}/{i}", d["image"], cam, np.asarray(d["xyz"], np.float32),
                          d.get("intensity"), T, calibration_group("synthetic", T))

        refs.append(SampleRef(f"synthetic/{seed}/{i}", load))
    return refs


def parse_data(spec: str) -> list[SampleRef]:
    """``frames:INDEX`` | ``kitti:PATH[@SEQ,SEQ]`` | ``nuscenes:PATH[@CAMERA]`` | ``synthetic:N``."""
    kind, sep, arg = spec.partition(":")
    if not sep or not arg:
        raise InputError(f"--data {spec!r}: use frames:INDEX, kitti:PATH, nuscenes:PATH or synthetic:N")
    if kind == "frames":
        return frames_index(arg)
    if kind == "kitti":
        path, _, seqs = arg.partition("@")
        return kitti_odometry(path, [s for s in seqs.split(",") if s] or None)
    if kind == "nuscenes":
        path, _, cam = arg.partition("@")
        return nuscenes(path, camera=cam or "CAM_FRONT")
    if kind == "synthetic":
        try:
            n = int(arg)
        except ValueError as err:
            raise InputError(f"--data synthetic:{arg}: N must be a whole number of samples") from err
        return synthetic(n)
    raise InputError(f"--data kind {kind!r} unknown: use frames, kitti, nuscenes or synthetic")
