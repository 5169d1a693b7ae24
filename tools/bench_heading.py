"""The direction of travel at the truth: how far the pairs turn a rotation that is right.

    .venv/bin/python tools/bench_heading.py                 # the bench's synthetic drives, 4 pairs each
    .venv/bin/python tools/bench_heading.py --pairs 8 --logs my.mcap:my.gt.yaml

For each log it measures the direction of travel as `calib run` does (calib.geometry.motion_heading on
--pairs consecutive frame pairs spread over the drive, raw scans) and prints, at the ground truth, each
pair's angle, their median (travel_check.judge_heading's number), the pairs' mean turn
(motion_heading.heading_correction) and that turn in standard errors of their scatter. These are the noise
the thresholds travel_check.HEADING_WARN_DEG, HEADING_REFUTE_DEG and HEADING_SIGMAS must clear; a last line sums
them up. Logs with fewer than two usable pairs (frames not consecutive: the real KITTI four) are left out.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from bench_run import default_logs, ground_truth, seed_sweep_logs  # noqa: E402

from calib.geometry.motion_heading import heading_error_deg, heading_pair, usable_pairs  # noqa: E402
from calib.io import open_log, plan_sync  # noqa: E402
from calib.pipeline import RunConfig, _heading_frames  # noqa: E402
from calib.travel_check import mean_turn_deg  # noqa: E402


def truth_pairs(log_path: Path, topic: str | None, count: int) -> list:
    """The HeadingPairs `calib run` would measure on ``count`` pairs of the log (its stage 1c frames)."""
    with open_log(str(log_path)) as log:
        plan = plan_sync(log, camera_topic=topic, lidar_topic=None, intrinsics=None)
        frames = _heading_frames(log, plan, RunConfig(heading_pairs=count))
    return usable_pairs([heading_pair(a, b) for a, b in frames])[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", nargs="*", help="LOG:GT pairs (default: the bench's synthetic drives)")
    ap.add_argument("--pairs", type=int, default=4, help="consecutive frame pairs per log (RunConfig.heading_pairs)")
    args = ap.parse_args(argv)
    if args.logs:
        logs = [tuple(Path(x) for x in item.split(":", 1)) for item in args.logs]
    else:
        logs = [lg for lg in default_logs() + seed_sweep_logs()
                if not lg[0].stem.startswith(("kitti", "pjlab", "nuscenes"))]  # real: no consecutive frames
    print("| log | pairs | angle per pair (deg) | median | mean turn (deg) | standard errors |")
    print("|---|---|---|---|---|---|")
    turns, errors = [], []
    for log_path, gt_path in logs:
        topic, T = next(iter(ground_truth(gt_path).items()))
        pairs = truth_pairs(log_path, topic, args.pairs)
        if len(pairs) < 2:
            print(f"| {log_path.stem} | {len(pairs)} | (fewer than 2 pairs) | | | |")
            continue
        angles = [heading_error_deg(T, [p]) for p in pairs]
        _, turn, se = mean_turn_deg(T, pairs)
        turns.append(turn)
        errors.append(turn / se)
        print(f"| {log_path.stem} | {len(pairs)} | {' '.join(f'{a:.1f}' for a in angles)} | {np.median(angles):.2f} | "
              f"{turn:.2f} | {errors[-1]:.1f} |", flush=True)
    if turns:
        print(f"\n{len(turns)} logs at the truth: mean turn {min(turns):.2f}-{max(turns):.2f} deg "
              f"(median {np.median(turns):.2f}); standard errors {min(errors):.1f}-{max(errors):.1f}, "
              f"beyond 3 on {sum(e > 3 for e in errors)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
