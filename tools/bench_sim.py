"""Benchmark calib.sim: training samples per second (160x512 image + 64-beam scan), scene building included.

    .venv/bin/python tools/bench_sim.py --samples 64 --views-per-scene 32 --threads 2

Prints one JSON line: samples/s, seconds per sample, scene-build share, points per scan, the load
average during the run (the machine may be shared: a high load means the number is a lower bound).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--views-per-scene", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2, help="ray-casting threads (the target is 2 cores)")
    ap.add_argument("--lidar", default="hdl64")
    ap.add_argument("--height", type=int, default=160)
    ap.add_argument("--width", type=int, default=512)
    ap.add_argument("--column-scale", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    import cv2

    cv2.setNumThreads(args.threads)
    from calib.sim.sampler import SimSampler

    s = SimSampler(args.seed, (args.height, args.width), args.lidar, views_per_scene=args.views_per_scene,
                   column_scale=args.column_scale, nthreads=args.threads)
    s.sample(10**6)  # warm up imports and the open3d runtime on a scene that is not measured
    s.scene_build_s = 0.0
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    pts = [len(s.sample(i)["xyz"]) for i in range(args.samples)]
    dt = time.perf_counter() - t0
    print(json.dumps({
        "samples": args.samples, "seconds": round(dt, 2), "samples_per_s": round(args.samples / dt, 2),
        "s_per_sample": round(dt / args.samples, 4), "scene_build_share": round(s.scene_build_s / dt, 3),
        "scenes": -(-args.samples // args.views_per_scene), "points_per_scan_mean": int(np.mean(pts)),
        "image": [args.height, args.width], "lidar": args.lidar, "threads": args.threads,
        "loadavg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)], "cpus": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
    }))


if __name__ == "__main__":
    main()
