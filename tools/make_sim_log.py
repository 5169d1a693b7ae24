"""Make synthetic drive logs (and KITTI-style folders) with exact ground truth.

    .venv/bin/python tools/make_sim_log.py sample_logs/sim_kitti_like.mcap --frames 77 --preset kitti_like
    .venv/bin/python tools/make_sim_log.py /tmp/d.bag --fmt ros1-bag --preset small --lidar vlp16 --frames 20
    .venv/bin/python tools/make_sim_log.py /tmp/kitti --kitti --sequences 2 --frames 50

Each log gets ``<name>.gt.yaml`` beside it (canonical calibration.yaml with the true T_cam_lidar).
The main benchmark's drive is the first command: seed 0, 77 frames, kitti_like rig (HDL-64E + camera 2).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing


def main() -> None:
    from calib.sim.lidar import LIDAR_MODELS
    from calib.sim.rig import RIG_PRESETS
    from calib.sim.writers import LOG_FORMATS, make_dataset, make_log

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", help="log path (.mcap / .bag / a folder for ros2-db3, ros2-mcap) or, with --kitti, a folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=77)
    ap.add_argument("--preset", default="kitti_like", choices=sorted(RIG_PRESETS))
    ap.add_argument("--lidar", default=None, choices=sorted(LIDAR_MODELS), help="override the preset's LiDAR")
    ap.add_argument("--fmt", default="mcap-ros2", choices=LOG_FORMATS)
    ap.add_argument("--time-offset-ms", type=float, default=0.0, help="camera exposure minus LiDAR-forward time")
    ap.add_argument("--encoding", default="rgb8", help="image encoding: rgb8, bgr8, mono8, jpeg, png, ...")
    ap.add_argument("--speed", type=float, default=8.0, help="vehicle speed, m/s")
    ap.add_argument("--no-motion-distortion", action="store_true")
    ap.add_argument("--column-scale", type=float, default=1.0, help="< 1 thins the LiDAR's azimuth sampling")
    ap.add_argument("--tf", action="store_true", help="also write /tf_static with the true sensor poses")
    ap.add_argument("--kitti", action="store_true", help="write a KITTI-odometry folder instead of a log")
    ap.add_argument("--sequences", type=int, default=1, help="with --kitti: number of drives (seeds seed..)")
    a = ap.parse_args()
    t0 = time.perf_counter()
    if a.kitti:
        out = make_dataset(a.out, a.seed, a.sequences, a.frames, a.lidar, a.preset, a.time_offset_ms, a.speed,
                           not a.no_motion_distortion, a.column_scale)
        print(f"wrote {out} ({a.sequences} sequences x {a.frames} frames) in {time.perf_counter() - t0:.1f} s")
        return
    res = make_log(a.out, a.seed, a.frames, a.lidar, a.preset, a.fmt, a.time_offset_ms, a.encoding, a.speed,
                   not a.no_motion_distortion, a.column_scale, write_tf=a.tf)
    print(f"wrote {res['log']} and {res['ground_truth']} ({a.frames} frames) in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
