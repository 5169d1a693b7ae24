"""Time stage 2 of `calib run` frame by frame (deskewing, the network, PnP, the refinement's scene) in one process.

    .venv/bin/python tools/bench_stage2.py                          # 10 frames of the 77-frame drive
    .venv/bin/python tools/bench_stage2.py --log LOG --frames 20 --repeat 3

What a stage-2 worker does per frame (calib.pipeline.process_frame), with one torch and one BLAS thread as the
workers run: each frame decoded once (with its neighbouring scan), then processed ``--repeat`` times from a
copy; prints the median seconds per frame, then one profiled pass's time in its main parts (cumulative
seconds per frame under cProfile, which adds its own overhead: read the parts as shares). Two workers on a
2-core machine each take longer per frame than this (they share the cores' caches; docs/results.md, session
24): this is the work, not the wall time.
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PARTS = [  # (label, function as pstats names it: file suffix, function name)
    ("deskew: scan registration (open3d ICP, normals, voxels)", "geometry/ego_motion.py", "register"),
    ("deskew: scan lines", "geometry/lidar_edges.py", "scan_lines"),
    ("deskew: depth and intensity edges (range image)", "geometry/lidar_edges.py", "scan_edges"),
    ("deskew: moving the points", "geometry/ego_motion.py", "deskew"),
    ("network: point sampling", "model/preprocess.py", "sample_points"),
    ("network: forward pass", "model/network.py", "predict"),
    ("PnP (RANSAC, refinement)", "geometry/pnp.py", "solve_pnp_ransac"),
    ("refinement's scene (edge cost maps)", "refine_scene.py", "prepare_frames"),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", type=Path, default=ROOT / "calib_out" / "bench_logs" / "synthetic_kitti_77.mcap")
    ap.add_argument("--frames", type=int, default=10, help="frames spread over the log")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    import torch

    from calib._threads import one_thread_libraries
    from calib.io.sync import iter_frames, plan_sync
    from calib.model.api import load_estimator
    from calib.pipeline import RunConfig, process_frame

    torch.set_num_threads(1)
    one_thread_libraries()
    pairs = len(plan_sync(str(args.log)).pairs)
    wanted = set(np.linspace(0, pairs - 1, min(args.frames, pairs)).astype(int).tolist())
    frames = list(iter_frames(str(args.log), frame_indices=wanted, neighbour_scans=True))
    estimator, config, T0 = load_estimator(None), RunConfig(), np.eye(4)
    process_frame(copy.deepcopy(frames[0]), T0, estimator, config)  # numba's cache and torch warmed, not counted
    seconds = []
    for _ in range(args.repeat):
        for f in frames:
            g = copy.deepcopy(f)
            t = time.perf_counter()
            process_frame(g, T0, estimator, config)
            seconds.append(time.perf_counter() - t)
    profile = cProfile.Profile()
    copies = [copy.deepcopy(f) for f in frames]
    profile.enable()
    for g in copies:
        process_frame(g, T0, estimator, config)
    profile.disable()
    stats = pstats.Stats(profile).stats
    print(f"{args.log.name}: {len(frames)} frames x {args.repeat}, one process, one thread; "
          f"process_frame median {1e3 * np.median(seconds):.1f} ms a frame (min {1e3 * min(seconds):.1f})\n")
    print("| part (profiled pass) | ms a frame |\n|---|---|")
    total = sum(v[3] for k, v in stats.items() if k[0].endswith("calib/pipeline.py") and k[2] == "process_frame")
    for label, suffix, name in PARTS:
        cum = sum(v[3] for k, v in stats.items() if k[0].endswith(suffix) and k[2] == name)
        print(f"| {label} | {1e3 * cum / len(frames):.1f} |")
    print(f"| process_frame, all of it (profiled) | {1e3 * total / len(frames):.1f} |")


if __name__ == "__main__":
    main()
