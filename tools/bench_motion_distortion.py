"""How much un-deskewed LiDAR scans cost `calib run`: the same drive with and without motion distortion.

    .venv/bin/python tools/bench_motion_distortion.py

Two 16-frame synthetic drives (KITTI-like rig, 8 m/s, seed 5) differing only in motion distortion (each
point measured from the vehicle pose at its own time in the sweep), each calibrated from a prior 1 deg /
5 cm off the truth: the undistorted drive without deskewing (the ideal), the distorted drive without and
with deskewing (RunConfig.deskew: scan-to-scan ego-motion, calib/geometry/ego_motion.py). The undistorted
drive is not deskewed: the simulator still writes point times for it, which no real sensor would do.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_run import CACHE, ground_truth, offset_prior  # noqa: E402

from calib.geometry.metrics import pose_errors  # noqa: E402
from calib.pipeline import RunConfig, run_camera  # noqa: E402


def main() -> None:
    from calib.model.api import load_estimator
    from calib.sim.writers import make_log

    est = load_estimator()
    CACHE.mkdir(parents=True, exist_ok=True)
    print("| motion distortion | deskewed | start of the kept refinement | verdict | rot err (deg) | trans err (cm) "
          "| per camera axis (cm) | s/frame |")
    print("|---|---|---|---|---|---|---|---|")
    for distorted, deskew in ((False, False), (True, False), (True, True)):
        log = CACHE / f"drive16_motion_{'on' if distorted else 'off'}.mcap"
        if not log.exists():
            make_log(log, seed=5, frames=16, camera="kitti_like", image_encoding="jpeg", motion_distortion=distorted)
        (_, T_gt), = ground_truth(log.with_suffix("").with_suffix(".gt.yaml")).items()
        run = run_camera(str(log), None, None, None, offset_prior(T_gt, 1.0, 0.05, seed=1), est,
                         RunConfig(max_frames=16, deskew=deskew), lambda *a: None)
        e = pose_errors(T_gt, run.T_final)
        print(f"| {'on' if distorted else 'off'} | {'yes' if deskew else 'no'} | {run.refine_start} | "
              f"{run.verdict.verdict} | {e['rot_deg']:.3f} | {100 * e['trans_m']:.1f} | "
              f"{np.round(np.array(e['trans_axis_m']) * 100, 1).tolist()} | "
              f"{run.timings['total_s'] / run.timings['frames']:.2f} |", flush=True)


if __name__ == "__main__":
    main()
