"""Intrinsics whose focal length is off (calib/focal_check.py): each synthetic drive run with the camera's true
intrinsics and with its focal lengths scaled (as a user's stale or poor camera calibration, passed like
--intrinsics), from each prior; per run the final error, the verdict and what the focal check found.

    .venv/bin/python tools/bench_focal.py --scales 1,1.02,0.98 --priors none,1:0.05
    .venv/bin/python tools/bench_focal.py --scales 1 --seed-sweep --priors none    # false alarms on true intrinsics
    .venv/bin/python tools/bench_focal.py --logs LOG:GT ... --set focal_check=false  # the runs without the check

Default logs: FOCAL_SWEEP (16-frame drives of bench_run's SEED_SWEEP: forward, side and rear cameras) and the
sample log. The table's "found" is the focal length the frames fit best over the one given (FocalCheck.scale):
for a focal scaled by s the true one is 1 / s of it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_run import CACHE, TARGET, _sim_log, bench_one, ground_truth, priors, seed_sweep_logs  # noqa: E402

from calib.export.canonical import read_calibration  # noqa: E402
from calib.focal_check import scaled_focal  # noqa: E402
from calib.run_config import RunConfig  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FOCAL_SWEEP = [(13, "hdl64", "kitti_like"), (21, "vlp32c", "kitti_like"), (37, "vlp32c", "kitti_like"),
               (43, "hdl64", "kitti_like"), (61, "hdl64", "side"), (67, "vlp32c", "rear")]


def _named(row: dict) -> bool:
    """The verdict names the intrinsics (focal_check.judge_focal's reason)."""
    return any("do not fit its images" in reason for reason in row["reasons"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", nargs="*", help="LOG:GT pairs (default: FOCAL_SWEEP and the sample log)")
    ap.add_argument("--seed-sweep", action="store_true", help="bench_run's SEED_SWEEP drives instead")
    ap.add_argument("--scales", default="1,1.02,0.98", help="comma list: the focal lengths given, over the true one")
    ap.add_argument("--priors", default="none,1:0.05")
    ap.add_argument("--max-frames", type=int, default=50)
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="RunConfig overrides")
    args = ap.parse_args()
    from calib.model.api import load_estimator

    estimator = load_estimator(None)
    if args.logs:
        logs = [tuple(Path(x) for x in s.split(":")) for s in args.logs]
    elif args.seed_sweep:
        logs = seed_sweep_logs()
    else:
        logs = [_sim_log(CACHE, seed, lidar, 16, rig, "", write_tf=True) for seed, lidar, rig in FOCAL_SWEEP]
        logs.append((ROOT / "sample_logs/synthetic_drive.mcap", ROOT / "sample_logs/synthetic_drive.gt.yaml"))
    overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    config = RunConfig.from_dict({"max_frames": args.max_frames, **overrides})
    head = ("| log | prior | focal given | final (deg / cm) | verdict (stated 1-sigma deg / cm) | focal found | "
            "lead (s.e.) | intrinsics named in the verdict |")
    print(head + "\n" + "|---" * 8 + "|", flush=True)
    rows = []
    for log, gt_path in logs:
        (topic, T_gt), = ground_truth(gt_path).items()
        camera = read_calibration(gt_path).camera  # the ground truth is a canonical calibration.yaml
        for scale in (float(s) for s in args.scales.split(",")):
            for label, prior in priors(T_gt, args.priors):
                try:
                    r = bench_one(log, topic, T_gt, prior, label, estimator, config, scaled_focal(camera, scale))
                except Exception as err:  # a benchmark reports failures as rows
                    print(f"| {log.stem} | {label} | {scale:g} | {type(err).__name__}: {err} | | | | |", flush=True)
                    continue
                rows.append(r := {**r, "given": scale})
                f = r["focal"]
                found = "-" if f is None else f"{f.scale:.4f}"
                lead = "-" if f is None else f"{f.lead_sigmas:.1f}"
                named = "-" if f is None else ("no" if not f.off else "yes" if _named(r) else "a note (FAIL already)")
                print(f"| {log.stem} | {label} | {scale:g} | {r['final_rot']:.3f} / {100 * r['final_tr']:.1f} | "
                      f"{r['verdict']} ({r['sigma_rot']:.2f} / {100 * r['sigma_tr']:.1f}) | {found} | {lead} | {named} |",
                      flush=True)
    print()
    print("| focal given | runs | within target | PASS / WARN / FAIL | PASS beyond target | intrinsics named in the verdict |")
    print("|---|---|---|---|---|---|")
    for scale in sorted({r["given"] for r in rows}):
        got = [r for r in rows if r["given"] == scale]
        within = [r["final_rot"] <= TARGET[0] and r["final_tr"] <= TARGET[1] for r in got]
        tally = " / ".join(str(sum(r["verdict"] == v for r in got)) for v in ("PASS", "WARN", "FAIL"))
        wrong = sum(r["verdict"] == "PASS" and not w for r, w in zip(got, within))
        named = sum(_named(r) for r in got)
        checked = sum(r["focal"] is not None for r in got)
        print(f"| {scale:g} | {len(got)} | {sum(within)} | {tally} | {wrong} | {named} of {checked} checked |")


if __name__ == "__main__":
    main()
