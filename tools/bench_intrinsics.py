"""Intrinsics that do not fit the images (calib/intrinsics_check.py): each synthetic drive run with the camera's
true intrinsics and with wrong ones (as a user's stale or poor camera calibration, or the wrong one for the images,
passed like --intrinsics), from each prior; per run the final error, the verdict and what each check found.

    .venv/bin/python tools/bench_intrinsics.py --given true,focal:1.02,focal:0.98 --priors none,1:0.05
    .venv/bin/python tools/bench_intrinsics.py --given true --seed-sweep --priors none    # false alarms
    .venv/bin/python tools/bench_intrinsics.py --given k1:0,k1x:0.5 --logs LOG:GT ...     # raw images, no D
    .venv/bin/python tools/bench_intrinsics.py --given focal:1.02 --set focal_check=false # without the check

--given: ``true``; ``focal:S`` the focal lengths times S; ``k1:V`` the lens' distortion replaced by plumb_bob
k1 = V alone (``k1:0``: raw images given no distortion); ``k1x:S`` every distortion coefficient times S;
``kitti_raw`` KITTI's raw camera 2 D (rectified images given the raw camera's distortion); ``cx:PX`` / ``cy:PX``
the principal point moved PX pixels; ``centre`` the principal point at the image's centre (a nominal K).
Default logs: INTRINSICS_SWEEP (16-frame drives of bench_run's SEED_SWEEP: forward, side and rear cameras) and the
sample log. The table's "found" is the change the frames fit best: the image's edge moved out (% of its radius;
focal, distortion) or the principal point moved (px; cx, cy), with its lead over the given in standard errors.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_run import CACHE, TARGET, _sim_log, bench_one, ground_truth, priors, seed_sweep_logs  # noqa: E402

from calib.export.canonical import read_calibration  # noqa: E402
from calib.intrinsics_check import AXES, scaled_focal, shifted_principal_point  # noqa: E402
from calib.run_config import RunConfig  # noqa: E402
from calib.types import CameraModel  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
INTRINSICS_SWEEP = [(13, "hdl64", "kitti_like"), (21, "vlp32c", "kitti_like"), (37, "vlp32c", "kitti_like"),
                    (43, "hdl64", "kitti_like"), (61, "hdl64", "side"), (67, "vlp32c", "rear")]
KITTI_RAW_D = np.array([-0.3691481, 0.1968681, 0.001353473, 0.0005677587, -0.06770705])  # KITTI raw camera 2
# (calib_cam_to_cam.txt, 2011_09_26): the D a rectified image is wrongly given when the raw camera's info is kept


def given_camera(camera: CameraModel, spec: str) -> CameraModel:
    """The intrinsics a run is given, from --given's ``spec`` and the true ``camera``."""
    kind, _, value = spec.partition(":")
    if kind == "true":
        return camera
    if kind == "focal":
        return scaled_focal(camera, float(value))
    if kind == "k1":
        return replace(camera, D=np.r_[float(value), np.zeros(4)], distortion_model="plumb_bob")
    if kind == "k1x":
        return replace(camera, D=camera.D * float(value))
    if kind == "kitti_raw":
        return replace(camera, D=KITTI_RAW_D.copy(), distortion_model="plumb_bob")
    if kind in ("cx", "cy"):
        row = int(kind == "cy")
        return shifted_principal_point(camera, row, float(value) / camera.K[row, row])
    if kind == "centre":
        K = camera.K.copy()
        K[0, 2], K[1, 2] = (camera.width - 1) / 2, (camera.height - 1) / 2
        return replace(camera, K=K)
    raise SystemExit(f"--given {spec!r}: use true, focal:S, k1:V, k1x:S, kitti_raw, cx:PX, cy:PX or centre")


def _named(row: dict) -> str:
    """Which intrinsics the verdict names (intrinsics_check.judge_intrinsics' reasons)."""
    named = [r for r in row["reasons"] if "do not fit its images" in r]
    def axis(reason: str) -> str:
        if "focal length" in reason:
            return "focal"
        return "distortion" if "radial distortion" in reason else "cx" if "(cx " in reason else "cy"

    return " + ".join(axis(r) for r in named) or "no"


def _judged_without(axes: set[str]) -> dict:
    """Wrap the pipeline's judge_intrinsics so each run also records the verdict it would have had without the
    ``axes``' checks (``record["without"]``), judged on the same answer; the latency's and readout's judgements
    after it are applied to that verdict too. The checks move no answer: a readout found is applied by the verdict
    before them, and only the latency check's start from the prior (on a FAIL) follows the verdict with them."""
    import copy

    import calib.pipeline as pipeline

    record = {}
    real_intrinsics, real_latency, real_readout = (pipeline.judge_intrinsics, pipeline.judge_latency,
                                                   pipeline.judge_readout)

    def judged(verdict, checks, notes):
        record["verdict"] = copy.deepcopy(verdict)
        real_intrinsics(record["verdict"], {name: c for name, c in checks.items() if name not in axes}, [])
        record["without"] = record["verdict"].verdict
        return real_intrinsics(verdict, checks, notes)

    def also_without(real):
        def judge(verdict, *args):
            if "verdict" in record:
                real(record["verdict"], *args[:3], [], *args[4:])
                record["without"] = record["verdict"].verdict
            return real(verdict, *args)
        return judge

    pipeline.judge_intrinsics = judged
    pipeline.judge_latency, pipeline.judge_readout = also_without(real_latency), also_without(real_readout)
    return record


def _found(check) -> str:
    if check is None:
        return "-"
    _, _, unit, scale = check.profile_axis()  # % of the edge's radius, or px
    return f"{check.offset * scale:+.1f} {unit} ({check.lead_sigmas:.1f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", nargs="*", help="LOG:GT pairs (default: INTRINSICS_SWEEP and the sample log)")
    ap.add_argument("--seed-sweep", action="store_true", help="bench_run's SEED_SWEEP drives instead")
    ap.add_argument("--given", default="true,focal:1.02,focal:0.98", help="comma list of the intrinsics given")
    ap.add_argument("--priors", default="none,1:0.05")
    ap.add_argument("--max-frames", type=int, default=50)
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="RunConfig overrides")
    ap.add_argument("--without", default="cx,cy", help="axes whose checks each verdict is also judged without")
    args = ap.parse_args()
    without_axes = set(filter(None, args.without.split(",")))
    record = _judged_without(without_axes)
    from calib.model.api import load_estimator

    estimator = load_estimator(None)
    if args.logs:
        logs = [tuple(Path(x) for x in s.split(":")) for s in args.logs]
    elif args.seed_sweep:
        logs = seed_sweep_logs()
    else:
        logs = [_sim_log(CACHE, seed, lidar, 16, rig, "", write_tf=True) for seed, lidar, rig in INTRINSICS_SWEEP]
        logs.append((ROOT / "sample_logs/synthetic_drive.mcap", ROOT / "sample_logs/synthetic_drive.gt.yaml"))
    overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    config = RunConfig.from_dict({"max_frames": args.max_frames, **overrides})
    print("| log | prior | intrinsics given | final (deg / cm) | verdict (stated 1-sigma deg / cm) | "
          + " | ".join(f"{axis.name} found (lead s.e.)" for axis in AXES) + " | named in the verdict | verdict "
          f"without {' or '.join(sorted(without_axes)) or '-'} |")
    print("|---" * (7 + len(AXES)) + "|", flush=True)
    rows = []
    for log, gt_path in logs:
        (topic, T_gt), = ground_truth(gt_path).items()
        camera = read_calibration(gt_path).camera  # the ground truth is a canonical calibration.yaml
        for spec in args.given.split(","):
            for label, prior in priors(T_gt, args.priors):
                record.clear()
                try:
                    r = bench_one(log, topic, T_gt, prior, label, estimator, config, given_camera(camera, spec))
                except Exception as err:  # a benchmark reports failures as rows
                    print(f"| {log.stem} | {label} | {spec} | {type(err).__name__}: {err} |" + " |" * (3 + len(AXES)),
                          flush=True)
                    continue
                rows.append(r := {**r, "given": spec, "without": record.get("without", r["verdict"])})
                named = _named(r)
                if named == "no" and r["verdict"] == "FAIL" and any(c.off for c in r["intrinsics"].values()):
                    named = "a note (FAIL already)"
                found = " | ".join(_found(r["intrinsics"].get(axis.name)) for axis in AXES)
                print(f"| {log.stem} | {label} | {spec} | {r['final_rot']:.3f} / {100 * r['final_tr']:.1f} | "
                      f"{r['verdict']} ({r['sigma_rot']:.2f} / {100 * r['sigma_tr']:.1f}) | {found} | {named} | "
                      f"{r['without']} |", flush=True)
    print()
    print("| intrinsics given | runs | within target | PASS / WARN / FAIL (without) | PASS / WARN beyond target "
          "(without) | named: focal / distortion / cx / cy / several |")
    print("|---|---|---|---|---|---|")
    for spec in dict.fromkeys(r["given"] for r in rows):
        got = [r for r in rows if r["given"] == spec]
        within = [r["final_rot"] <= TARGET[0] and r["final_tr"] <= TARGET[1] for r in got]
        tally = " / ".join(f"{sum(r['verdict'] == v for r in got)} ({sum(r['without'] == v for r in got)})"
                           for v in ("PASS", "WARN", "FAIL"))
        beyond = [[sum(r[key] == v and not w for r, w in zip(got, within)) for v in ("PASS", "WARN")]
                  for key in ("verdict", "without")]
        wrong = f"{beyond[0][0]} / {beyond[0][1]} ({beyond[1][0]} / {beyond[1][1]})"
        names = [_named(r) for r in got]
        checked = sum(bool(r["intrinsics"]) for r in got)
        counts = " / ".join(str(sum(axis.name in n.split(" + ") for n in names)) for axis in AXES)
        print(f"| {spec} | {len(got)} | {sum(within)} | {tally} | {wrong} | {counts} / "
              f"{sum('+' in n for n in names)} of {checked} checked |")


if __name__ == "__main__":
    main()
