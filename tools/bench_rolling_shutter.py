"""Benchmark a rolling shutter (calib/rolling_shutter.py, its readout solved in calib/latency_check.py) on
simulated drives whose camera reads its rows out over ``readout`` ms (calib.sim's readout_ms).

    .venv/bin/python tools/bench_rolling_shutter.py                  # every drive below
    .venv/bin/python tools/bench_rolling_shutter.py --readouts 30 --priors none --drives 1

For each drive, readout and start it runs `calib run`'s pipeline three ways: ``on`` (the default: the readout
solved where the car moves, the camera calibrated again where it matters), ``off`` (readout_check off: what
the code did before, a global shutter assumed) and, for a rolling shutter, ``given`` (--readout-ms the true
readout). It prints the readout found on the first run, the one the answer used, what was left, the final
error against the truth and the verdict. Logs are made on first use under calib_out/bench_logs/latency/.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_latency import bench_one, drive_log  # noqa: E402
from bench_run import priors  # noqa: E402

from calib.pipeline import RunConfig  # noqa: E402

# (seed, LiDAR, rig, motion, speed m/s, latency ms): 60 frames each; motion as bench_latency.drive_log's swing
DRIVES = [(13, "hdl64", "kitti_like", 0, 8.0, 0.0),  # one speed, the seed's gentle weave
          (13, "hdl64", "kitti_like", 0, 15.0, 0.0),  # a highway speed
          (13, "hdl64", "kitti_like", "turn", 8.0, 0.0),  # weaving 1.5 m every 5 s
          (61, "vlp32c", "side", 0, 12.0, 0.0),  # a side camera: the car's motion runs across its rows
          (21, "hdl64", "kitti_like", 5.0, 8.0, 20.0)]  # speeding up and slowing down, stamped 20 ms late too


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--readouts", nargs="*", type=float, default=[0.0, 30.0])
    ap.add_argument("--priors", default="none,1:0.05")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--max-frames", type=int, default=50)
    ap.add_argument("--drives", type=int, nargs="*", default=None, help="indices into DRIVES (default: all)")
    ap.add_argument("--modes", default="on,off,given", help="which of on, off, given to run")
    args = ap.parse_args()
    from calib.model.api import load_estimator

    estimator = load_estimator(None)
    drives = DRIVES if args.drives is None else [DRIVES[i] for i in args.drives]
    modes = args.modes.split(",")
    print("| drive | readout (ms) | prior | mode | first run found (ms) | answer's readout (ms) | left (ms) | "
          "latency used (ms) | final error (deg / cm) | verdict (1-sigma deg / cm) | s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for seed, lidar, rig, motion, speed, latency in drives:
        for readout in args.readouts:
            log = drive_log(seed, lidar, rig, motion, latency, args.frames, readout, speed)
            for spec in args.priors.split(","):
                label = priors(np.eye(4), spec)[0][0]
                for mode in modes:
                    if mode == "given" and not readout:
                        continue  # (a global shutter given is "on" without the rows moved: the same as on)
                    settings = {"on": {}, "off": {"readout_check": False},
                                "given": {"readout_ms": readout}}[mode]
                    config = RunConfig(max_frames=args.max_frames, **settings)
                    try:
                        r = bench_one(log, spec, estimator, config)
                    except Exception as err:  # a benchmark reports failures as rows
                        print(f"| {log.stem} | {readout:g} | {label} | {mode} | {type(err).__name__}: {err} ||||||||",
                              flush=True)
                        continue
                    print(f"| {log.stem} | {readout:g} | {label} | {mode} | {r['readout_first']} | {r['readout']:.1f} | "
                          f"{r['readout_left']} | {r['applied']:.1f} | {r['rot']:.3f} / {100 * r['tr']:.1f} | "
                          f"{r['verdict']} ({r['sigma'][0]:.2f} / {100 * r['sigma'][1]:.1f}) | {r['s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
