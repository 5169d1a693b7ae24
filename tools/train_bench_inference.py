"""Time ``load_estimator().correspondences`` on three real frames (KITTI, nuScenes, PJLab sizes).

    .venv/bin/python tools/train_bench_inference.py --threads 2
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.geometry.se3 import transform_points  # noqa: E402
from calib.io.datasets import frames_index  # noqa: E402
from calib.model.api import load_estimator  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", default="/work/shared/data/real/frames.json")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    est = load_estimator(a.weights)
    refs = frames_index(a.frames)
    for i in (0, 5, 11):
        s = refs[i].load()
        xyz = transform_points(s.T_cam_lidar_gt, s.xyz)
        est.correspondences(s.image, s.camera, xyz, s.intensity)  # warm-up
        ts = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            est.correspondences(s.image, s.camera, xyz, s.intensity)
            ts.append(time.perf_counter() - t0)
        print(f"{s.key}: {s.image.shape[1]}x{s.image.shape[0]}, {len(s.xyz)} points: "
              f"median {np.median(ts):.3f} s, min {min(ts):.3f} s ({a.threads} threads)")


if __name__ == "__main__":
    main()
