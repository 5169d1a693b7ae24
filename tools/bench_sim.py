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


def _worker(args: argparse.Namespace, indices: list[int], threads: int) -> dict:
    """Sample ``indices`` in a fresh process; timings start after a warm-up sample on another scene."""
    import cv2

    cv2.setNumThreads(1)
    from calib.sim.sampler import SimSampler

    s = SimSampler(args.seed, (args.height, args.width), args.lidar, views_per_scene=args.views_per_scene,
                   column_scale=args.column_scale, nthreads=threads)
    s.sample(10**6)  # warm up imports and the open3d runtime on a scene that is not measured
    s.scene_build_s = 0.0
    t0, c0 = time.time(), time.process_time()
    pts = [len(s.sample(i)["xyz"]) for i in indices]
    return {"t0": t0, "t1": time.time(), "cpu": time.process_time() - c0, "build": s.scene_build_s, "pts": pts}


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
    ap.add_argument("--workers", type=int, default=1,
                    help="processes sampling disjoint scenes (a DataLoader with num_workers); each casts with "
                         "threads/workers threads")
    args = ap.parse_args()
    n, w = args.samples, max(1, args.workers)
    load0 = os.getloadavg()[0]
    if w == 1:
        runs = [_worker(args, list(range(n)), args.threads)]
    else:  # split by whole scenes so each worker reuses its scenes like a DataLoader worker would
        import multiprocessing as mp

        per = -(-n // w)
        chunks = [list(range(k * per, min(n, (k + 1) * per))) for k in range(w)]
        with mp.get_context("spawn").Pool(w) as pool:
            runs = pool.starmap(_worker, [(args, c, max(1, args.threads // w)) for c in chunks])
    dt = max(r["t1"] for r in runs) - min(r["t0"] for r in runs)
    cpu = sum(r["cpu"] for r in runs)
    pts = [p for r in runs for p in r["pts"]]
    build = sum(r["build"] for r in runs)
    print(json.dumps({
        "samples": args.samples, "seconds": round(dt, 2), "samples_per_s": round(args.samples / dt, 2),
        "s_per_sample": round(dt / args.samples, 4), "cpu_s_per_sample": round(cpu / args.samples, 4),
        # CPU seconds of all threads: with the cores to itself a sample takes between cpu/threads and cpu
        "samples_per_s_free_cores_bounds": [round(args.samples / cpu, 2), round(args.samples * args.threads / cpu, 2)], "scene_build_share_cpu": round(build / cpu, 3), "workers": w,
        "scenes": -(-args.samples // args.views_per_scene), "points_per_scan_mean": int(np.mean(pts)),
        "image": [args.height, args.width], "lidar": args.lidar, "threads": args.threads,
        "loadavg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)], "cpus": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
    }))


if __name__ == "__main__":
    main()
