"""Benchmark the camera-latency check (calib/latency_check.py) on simulated drives whose camera stamps lie.

    .venv/bin/python tools/bench_latency.py                    # every drive below, with the check and without
    .venv/bin/python tools/bench_latency.py --latencies 0 30 --priors none

Each drive speeds up and slows down (calib.sim: speed_swing_mps about 8 m/s, an 8 s period) and its camera is
stamped ``latency`` ms after each exposure (stamp_latency_ms: nothing in the log shows it). For each drive and
start it runs `calib run`'s pipeline with the latency check (the default) and without it, and prints the
latency found on the first run, the one the answer used, the final error against the truth and the verdict.
Logs are made on first use under calib_out/bench_logs/latency/.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_run import ground_truth, priors  # noqa: E402

from calib.geometry.metrics import pose_errors  # noqa: E402
from calib.latency_check import LATENCY_REASON, READOUT_REASON  # noqa: E402
from calib.pipeline import RunConfig, run_camera  # noqa: E402
from calib.quality import sigmas  # noqa: E402

CACHE = ROOT / "calib_out" / "bench_logs" / "latency"
DRIVES = [(13, "hdl64", "kitti_like", 5.0), (21, "hdl64", "kitti_like", 2.0), (3, "vlp32c", "kitti_like", 5.0),
          (61, "vlp32c", "side", 5.0),  # (seed, LiDAR, rig, speed swing m/s): 60 frames each
          (13, "hdl64", "kitti_like", "turn")]  # at one speed, weaving 1.5 m every 5 s (turning at up to 0.3 rad/s)


def drive_log(seed: int, lidar: str, rig: str, swing, latency_ms: float, frames: int, readout_ms: float = 0.0,
              speed_mps: float = 8.0) -> Path:
    """The drive's log, made on first use. ``swing``: the speed's swing (m/s), "turn" (one speed, weaving) or
    0 (one speed, the seed's gentle weave); ``readout_ms``: a rolling shutter's readout (0: global)."""
    from calib.sim.writers import make_log

    CACHE.mkdir(parents=True, exist_ok=True)
    motion = "turn" if swing == "turn" else f"swing{swing:g}"
    shutter = f"_rs{readout_ms:g}" if readout_ms else ""
    speed = "" if speed_mps == 8.0 else f"_v{speed_mps:g}"
    log = CACHE / (f"{'' if rig == 'kitti_like' else rig + '_'}seed{seed}_{lidar}{speed}_{motion}_late{latency_ms:g}"
                   f"{shutter}_{frames}.mcap")
    if not log.exists():
        how = dict(weave_m=1.5, weave_period_s=5.0) if swing == "turn" else dict(speed_swing_mps=swing)
        how.update(readout_ms=readout_ms, speed_mps=speed_mps)
        make_log(log, seed=seed, frames=frames, lidar_model=lidar, camera=rig, image_encoding="jpeg",
                 stamp_latency_ms=latency_ms, **how)
    return log


def bench_one(log: Path, prior_spec: str, estimator, config: RunConfig) -> dict:
    """One run: ``prior_spec`` one item of bench_run.priors' spec ("none", "1:0.05")."""
    topic, T_gt = next(iter(ground_truth(log.with_suffix("").with_suffix(".gt.yaml")).items()))
    t0 = time.perf_counter()
    run = run_camera(str(log), topic, None, None, priors(T_gt, prior_spec)[0][1], estimator, config, lambda *a: None)
    e = pose_errors(T_gt, run.T_final)
    first = next((r for r in run.verdict.reasons if r.startswith(LATENCY_REASON + " by ")), "")
    found = run.latency
    return {"rot": e["rot_deg"], "tr": e["trans_m"], "verdict": run.verdict.verdict, "applied": run.camera_latency_ms,
            "first": first.removeprefix(LATENCY_REASON + " by ").split(" (from")[0] if first else "-",
            "left": (found.describe().split(" (")[0].removesuffix(" ms") if found is not None and found.measured
                     else "-" if found is None else "not measured"),
            "sigma": [float(np.max(s)) for s in sigmas(run.covariance)], "s": time.perf_counter() - t0,
            "readout": run.readout_ms, "readout_first": _between(run.verdict.reasons, READOUT_REASON + ": its rows were "
                                                                 "read out over ", " (from"),
            "readout_left": (found.describe_readout().split(" (")[0].removesuffix(" ms") if found is not None
                             and found.readout_measured else "-" if found is None else "not measured")}


def _between(reasons: list[str], start: str, end: str) -> str:
    """The text after ``start`` up to ``end`` in the first reason that starts so, or "-"."""
    hit = next((r for r in reasons if r.startswith(start)), "")
    return hit.removeprefix(start).split(end)[0] if hit else "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--latencies", nargs="*", type=float, default=[0.0, 20.0, 45.0])
    ap.add_argument("--priors", default="none,1:0.05")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--max-frames", type=int, default=50)
    ap.add_argument("--drives", type=int, nargs="*", default=None, help="indices into DRIVES (default: all)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the runs with the check off")
    args = ap.parse_args()
    from calib.model.api import load_estimator

    estimator = load_estimator(None)
    drives = DRIVES if args.drives is None else [DRIVES[i] for i in args.drives]
    modes = [("on", True)] + ([] if args.no_baseline else [("off", False)])
    print("| drive | latency (ms) | prior | check | first run found (ms) | answer's latency (ms) | left (ms) | "
          "final error (deg / cm) | verdict (1-sigma deg / cm) | s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for seed, lidar, rig, swing in drives:
        for latency in args.latencies:
            log = drive_log(seed, lidar, rig, swing, latency, args.frames)
            for spec in args.priors.split(","):
                label = priors(np.eye(4), spec)[0][0]
                for mode, on in modes:
                    config = RunConfig(max_frames=args.max_frames, latency_check=on)
                    try:
                        r = bench_one(log, spec, estimator, config)
                    except Exception as err:  # a benchmark reports failures as rows
                        print(f"| {log.stem} | {latency:g} | {label} | {mode} | {type(err).__name__}: {err} |||||||", flush=True)
                        continue
                    print(f"| {log.stem} | {latency:g} | {label} | {mode} | {r['first']} | {r['applied']:.1f} | "
                          f"{r['left']} | {r['rot']:.3f} / {100 * r['tr']:.1f} | {r['verdict']} "
                          f"({r['sigma'][0]:.2f} / {100 * r['sigma'][1]:.1f}) | {r['s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
