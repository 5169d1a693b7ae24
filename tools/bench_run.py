"""Benchmark `calib run` end to end: accuracy per stage against ground truth, speed and peak memory.

    .venv/bin/python tools/bench_run.py                       # 77-frame drive, sample log, real logs
    .venv/bin/python tools/bench_run.py --logs my.mcap:my.gt.yaml --max-frames 30

For each log and each start (--priors: by default no prior, a rough prior 10 deg / 0.3 m off the truth
and a CAD-grade prior 1 deg / 5 cm off) it prints the error of the network's median single frame, the
fused answer and the final answer, which start the kept refinement came from (a key of
calib.pipeline.START_LABELS: fused, prior, colocated), the verdict, seconds per frame and the peak RSS. Logs it needs are made on first use (synthetic via calib.sim, real via
tools/make_real_logs.py from ../shared/data/real). A second table sets each verdict against the final
errors of its runs: how many PASS runs miss the 0.2 deg / 3 cm target (the tool confident and wrong).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib.geometry.metrics import pose_errors, rotation_error_deg  # noqa: E402
from calib.geometry.se3 import delta_size, make_T, so3_exp  # noqa: E402
from calib.pipeline import RunConfig, run_camera  # noqa: E402
from calib.quality import STATED_SIGMA_REASON, sigmas  # noqa: E402

CACHE = ROOT / "calib_out" / "bench_logs"


def ground_truth(path: Path) -> dict[str | None, np.ndarray]:
    """{camera topic: T_cam_lidar} from a calibration.yaml-style or a multi-camera gt file."""
    doc = yaml.safe_load(path.read_text())
    if "calib_version" in doc:
        return {doc["camera"]["topic"]: np.array(doc["T_cam_lidar"]["matrix"], float)}
    return {t: np.array(v["T_cam_lidar"], float) for t, v in doc["cameras"].items()}


def offset_prior(T_gt: np.ndarray, rot_deg: float, trans_m: float, seed: int) -> np.ndarray:
    """The truth moved by exactly rot_deg about a random axis and trans_m along a random direction."""
    rng = np.random.default_rng(seed)
    a, d = rng.normal(size=3), rng.normal(size=3)
    a, d = a / np.linalg.norm(a), d / np.linalg.norm(d)
    return make_T(so3_exp(np.radians(rot_deg) * a) @ T_gt[:3, :3], T_gt[:3, 3] + trans_m * d)


def default_logs() -> list[tuple[Path, Path]]:
    CACHE.mkdir(parents=True, exist_ok=True)
    synth = CACHE / "synthetic_kitti_77.mcap"
    if not synth.exists():
        from calib.sim.writers import make_log

        make_log(synth, seed=77, frames=77, camera="kitti_like", image_encoding="jpeg")
    logs = [(synth, synth.with_suffix("").with_suffix(".gt.yaml"))]
    sample = ROOT / "sample_logs" / "synthetic_drive.mcap"  # the shipped sample log `make demo` runs on
    logs.append((sample, sample.with_suffix("").with_suffix(".gt.yaml")))
    oblique = CACHE / "oblique_40.mcap"  # a camera no yaw hypothesis starts near
    if not oblique.exists():
        from calib.sim.writers import make_log

        make_log(oblique, seed=40, frames=40, camera="oblique", image_encoding="jpeg")
    logs.append((oblique, oblique.with_suffix("").with_suffix(".gt.yaml")))
    real = ROOT.parent / "shared" / "data" / "real"
    if real.exists():
        import subprocess

        names = ["kitti_4frames", "pjlab_2frames", "nuscenes_6cam"]
        if not all((CACHE / f"{n}.mcap").exists() for n in names):
            subprocess.run([sys.executable, str(ROOT / "tools" / "make_real_logs.py"), "--real", str(real),
                            "--out", str(CACHE)], check=True)
        logs += [(CACHE / f"{n}.mcap", CACHE / f"{n}.gt.yaml") for n in names]
    return logs


SEED_SWEEP = [(11, "vlp32c", 50), (11, "hdl64", 16), (3, "vlp32c", 16), (5, "vlp32c", 16), (7, "vlp32c", 16),
              (3, "hdl64", 16),  # (seed, LiDAR, frames): KITTI-like camera, roof LiDAR, as the sample log (seed 11)
              (13, "vlp32c", 16), (13, "hdl64", 16), (21, "vlp32c", 16), (21, "hdl64", 16),  # added in session 8,
              # first run after that session's changes were made: held out from them (docs/results.md, session 8)
              (31, "vlp32c", 16), (31, "hdl64", 16), (37, "vlp32c", 16), (37, "hdl64", 16),  # added in session 12,
              (41, "vlp32c", 16), (41, "hdl64", 16), (43, "vlp32c", 16), (43, "hdl64", 16),  # held out from every
              # change before them; with no prior 3 of the 8 are within 0.2 deg / 3 cm (docs/results.md, session 12)
              (47, "vlp16", 16), (47, "pandar40", 16), (47, "livox", 16),  # other LiDARs (session 12): the 16-beam
              # one FAILs from every start, the others reach 0.04-0.09 deg / 1.1-2.2 cm
              *[(seed, lidar, 16, rig) for seed in (61, 67) for lidar in ("vlp32c", "hdl64") for rig in ("side", "rear")],
              (61, "vlp32c", 16, "rear_far"), (67, "hdl64", 16, "rear_far"),  # other mounts (session 15; calib.sim.rig):
              # made and first run before judge_stated_sigma, whose WARNs 4.8-14.3 deg off had stated 1-sigma of 1.7-2.7 deg
              (47, "vlp16", 50), (53, "vlp16", 50), (59, "vlp16", 50),  # the 16-beam LiDAR over 50 frames (session
              # 18): within 0.12 deg / 3.3 cm from every start, where seed 47's 16 frames FAIL
              *[(71, lidar, 16, lens) for lens in ("wide", "fisheye") for lidar in ("vlp32c", "hdl64")]]  # distorted
# lenses (session 27; calib.sim.rig.wide / fisheye): a 100 deg barrel-distorted camera, a 180 deg fisheye


TURN_SWEEP = [(71, "hdl64", "fisheye"), (71, "hdl64", "wide"), (61, "hdl64", "side"), (67, "vlp32c", "side"),
              (67, "hdl64", "side"), (61, "vlp32c", "rear"), (13, "hdl64", "kitti_like"), (37, "vlp32c", "kitti_like")]
# (seed, LiDAR, rig): 40-frame drives weaving 1.5 m every 5 s at 8 m/s (turning at up to 17 deg/s), for the
# rotation the rig's turns give (session 28; calib/geometry/hand_eye.py): drives of SEED_SWEEP's that ended
# 1-30 deg off from no prior or the 10 deg one, and two that did not


def turn_sweep_logs() -> list[tuple[Path, Path]]:
    """The TURN_SWEEP drives, made on first use."""
    return [_sim_log(CACHE / "turns", seed, lidar, 40, rig, "_weave", weave_m=1.5, weave_period_s=5.0)
            for seed, lidar, rig in TURN_SWEEP]


UNTIMED_SWEEP = [(13, "hdl64", "kitti_like", 8.0, 0.0, 16), (13, "hdl64", "kitti_like", 15.0, 0.0, 16),
                 (21, "vlp32c", "kitti_like", 15.0, 0.0, 16), (61, "hdl64", "side", 8.0, -25.0, 16),
                 (61, "hdl64", "side", 8.0, 0.0, 16), (61, "vlp32c", "rear", 8.0, 0.0, 16),
                 (71, "hdl64", "fisheye", 8.0, 0.0, 40, "weave"), (61, "hdl64", "side", 8.0, 0.0, 40, "swing"),
                 (61, "hdl64", "side", 8.0, -25.0, 16, "end"), (13, "hdl64", "kitti_like", 15.0, 0.0, 16, "end"),
                 (61, "vlp32c", "rear", 8.0, -49.0, 16, "end")]
# (seed, LiDAR, rig, speed m/s, camera exposure minus the LiDAR's forward-facing instant (ms), frames[, how]), each
# drive written twice, with its points' times and without (session 29; calib/geometry/spin_timing.py): the side
# camera exposed as the LiDAR faces it (-25 ms: nuScenes' triggering) and as it faces forward (KITTI's: its view's
# points then 25 ms from its image, to the run a latency), the rear camera's view across the sweep's seam, the
# fisheye drive weaving 1.5 m every 5 s (its turns need each scan's motion), a side drive's speed swinging 5 m/s
# either side (where the latency check can tell those 25 ms), and three drives whose scans are stamped at their
# sweep's end (ROS's Velodyne drivers, nuScenes: a side camera's image then nearest the scan before the one its
# crossing is in, as nuScenes' front cameras are; a forward one's half a sweep from both; a rear camera exposed
# as the LiDAR faces it, the sweep's seam across its view, as nuScenes' back-left camera)
UNTIMED_HOW = {"weave": {"weave_m": 1.5, "weave_period_s": 5.0}, "swing": {"speed_swing_mps": 5.0},
               "end": {"lidar_stamp": "end"}}


def untimed_sweep_logs() -> list[tuple[Path, Path]]:
    """The UNTIMED_SWEEP drives, each as (timed, untimed) logs one after the other, made on first use."""
    out = []
    for seed, lidar, rig, speed, offset, frames, *how in UNTIMED_SWEEP:
        tag = f"_{speed:g}mps_{offset:+g}ms" + "".join(f"_{h}" for h in how)
        settings = {k: v for h in how for k, v in UNTIMED_HOW[h].items()}
        for timed in (True, False):
            out.append(_sim_log(CACHE / "untimed", seed, lidar, frames, rig, tag + ("" if timed else "_untimed"),
                                speed_mps=speed, time_offset_ms=offset, point_times=timed, **settings))
    return out


EGO_BODY_SWEEP = [(13, "hdl64", "kitti_like"), (21, "vlp32c", "kitti_like"), (37, "hdl64", "kitti_like"),
                  (61, "hdl64", "rear"), (67, "vlp32c", "rear"), (71, "hdl64", "wide"), (71, "hdl64", "fisheye")]
# (seed, LiDAR, rig): 16-frame drives of SEED_SWEEP's (or its mounts), each also written with the ego vehicle's
# body in the lower part of its images (session 30; calib.sim.ego_body: a bonnet under the forward cameras, a
# boot lid under the rear one, as nuScenes' back camera sees its car)


def ego_body_sweep_logs() -> list[tuple[Path, Path]]:
    """The EGO_BODY_SWEEP drives, each as (without, with the body) logs one after the other, made on first use."""
    return [_sim_log(CACHE / "ego_body", seed, lidar, 16, rig, f"_{body}", ego_body=body)
            for seed, lidar, rig in EGO_BODY_SWEEP for body in ("none", "hood")]


def seed_sweep_logs() -> list[tuple[Path, Path]]:
    """More synthetic drives beside the default ones (other streets, other LiDARs), made on first use."""
    return [_sim_log(CACHE, seed, lidar, frames, mount[0] if mount else "kitti_like", "", write_tf=True)
            for seed, lidar, frames, *mount in SEED_SWEEP]


def _sim_log(folder: Path, seed: int, lidar: str, frames: int, rig: str, tag: str, **how) -> tuple[Path, Path]:
    """(log, ground truth) of a `calib sim` drive named by its rig, seed, LiDAR, ``tag`` and frames, made on
    first use (``how``: make_log's other settings)."""
    from calib.sim.writers import make_log

    folder.mkdir(parents=True, exist_ok=True)
    log = folder / f"{'' if rig == 'kitti_like' else rig + '_'}seed{seed}_{lidar}{tag}_{frames}.mcap"
    if not log.exists():
        make_log(log, seed=seed, frames=frames, lidar_model=lidar, camera=rig, image_encoding="jpeg", **how)
    return log, log.with_suffix("").with_suffix(".gt.yaml")


def bench_one(log: Path, topic: str | None, T_gt: np.ndarray, prior, label: str, estimator, config: RunConfig,
              intrinsics=None) -> dict:
    t0 = time.perf_counter()
    run = run_camera(str(log), topic, None, intrinsics, prior, estimator, config, lambda *a: None)
    dt = time.perf_counter() - t0
    per_frame = [pose_errors(T_gt, e.T_cam_lidar) for e in run.estimates]
    row = {
        "log": log.stem, "camera": run.camera_topic, "prior": label, "frames": len(run.all_frames),
        "net_rot": float(np.median([p["rot_deg"] for p in per_frame])) if per_frame else float("nan"),
        "net_tr": float(np.median([p["trans_m"] for p in per_frame])) if per_frame else float("nan"),
        "fused_rot": pose_errors(T_gt, run.fusion.T_cam_lidar)["rot_deg"] if run.fusion else float("nan"),
        "fused_tr": pose_errors(T_gt, run.fusion.T_cam_lidar)["trans_m"] if run.fusion else float("nan"),
        "final_rot": pose_errors(T_gt, run.T_final)["rot_deg"],
        "final_tr": pose_errors(T_gt, run.T_final)["trans_m"],
        "refined": (run.refine_start if run.refine is not None and run.refine.accepted else "no"),
        "verdict": run.verdict.verdict,
        **dict(zip(("sigma_rot", "sigma_tr"), (float(np.max(sig)) for sig in sigmas(run.covariance)))),
        "s_per_frame": dt / max(len(run.all_frames), 1),
        "sweep": run.sweep,
        "basin": run.basin,
        "heading_deg": run.heading_err_deg,
        "stated_sigma_fail": any(r.startswith(STATED_SIGMA_REASON) for r in run.verdict.reasons),
        "latency": run.latency,
        "latency_applied_ms": run.camera_latency_ms,
        "readout_applied_ms": run.readout_ms,
        "prior_heading_tried": any(n.startswith("the direction of travel turns the --init prior") for n in run.notes),
        "motion": run.motion,  # the rotation the rig's turns gave (hand_eye.MotionRotation), or None
        "motion_rot": rotation_error_deg(run.motion.R, T_gt[:3, :3]) if run.motion is not None else float("nan"),
        "intrinsics": run.intrinsics,  # intrinsics_check.IntrinsicsCheck per axis checked
        "reasons": list(run.verdict.reasons),
    }
    return row


TARGET = (0.2, 0.03)  # deg, m: the target for the final answer on synthetic logs, no prior


def verdict_table(rows: list[dict]) -> str:
    """How well the verdict tracks the error: per verdict, the runs, their final error (median, worst) and how
    many miss TARGET. A PASS that misses it is the tool being confident and wrong."""
    out = ["| verdict | runs | final error median (deg / m) | worst (deg / m) | "
           f"beyond {TARGET[0]:g} deg or {100 * TARGET[1]:g} cm |",
           "|---|---|---|---|---|"]
    classes = [(v, [r for r in rows if r.get("verdict") == v]) for v in ("PASS", "WARN", "FAIL")]
    classes.append(("of which FAIL by the stated 1-sigma alone (a WARN before quality.judge_stated_sigma)",
                    [r for r in rows if r.get("stated_sigma_fail")]))
    for verdict, got in classes:
        if not got:
            continue
        rot, tr = np.array([r["final_rot"] for r in got]), np.array([r["final_tr"] for r in got])
        beyond = int(np.sum((rot > TARGET[0]) | (tr > TARGET[1])))
        out.append(f"| {verdict} | {len(got)} | {np.median(rot):.3f} / {np.median(tr):.3f} | "
                   f"{rot.max():.3f} / {tr.max():.3f} | {beyond} |")
    by_sigma = [f"{r['log']} ({r['prior']})" for r in classes[-1][1]]
    errors = sum("error" in r for r in rows)
    out.append(f"| no calibration (an error line) | {errors} | | | |")
    if by_sigma:
        out.append("\nFAIL by the stated 1-sigma alone: " + ", ".join(by_sigma))
    return "\n".join(out)


class TreeMemory:
    """Peak proportional set size (PSS) of this process and its workers together, sampled every 0.25 s:
    the forked workers share the parent's pages, so adding their RSS would count those pages twice."""

    def __init__(self) -> None:
        import threading

        self.peak_mb, self._stop = 0.0, threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import psutil

        me = psutil.Process()
        while not self._stop.wait(0.25):
            total = 0
            for p in [me, *me.children(recursive=True)]:
                try:
                    total += p.memory_full_info().pss
                except (psutil.Error, OSError):
                    pass
            self.peak_mb = max(self.peak_mb, total / 2**20)

    def stop(self) -> float:
        self._stop.set()
        self._thread.join()
        return self.peak_mb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", nargs="*", help="LOG:GT pairs (default: synthetic 77-frame drive + real logs)")
    ap.add_argument("--max-frames", type=int, default=50)
    ap.add_argument("--weights", default=None)
    ap.add_argument("--no-prior-only", action="store_true")
    ap.add_argument("--priors", default="none,10:0.3,1:0.05",
                    help="comma list of starts: none, or DEG:M (a prior that far off the truth, fixed seed)")
    ap.add_argument("--end-to-end", nargs="*", default=None,
                    help="logs to time as `calib run` in a fresh process (default: the first log)")
    ap.add_argument("--no-end-to-end", action="store_true")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="RunConfig overrides (as --config would set them), e.g. --set heading_starts=true joint_refine=false")
    ap.add_argument("--sweep-table", action="store_true",
                    help="also a table of the no-prior start sweeps: the winner's PnP inliers against the best start "
                         "pointing elsewhere (with --set motion_heading=false: the only evidence of the direction)")
    ap.add_argument("--basin-table", action="store_true",
                    help="also a table of each run's basin check (restarts around the edge answer)")
    ap.add_argument("--heading-table", action="store_true",
                    help="also a table of each answer against the direction of travel (travel_check.judge_heading)")
    ap.add_argument("--seed-sweep", action="store_true",
                    help="also the drives of SEED_SWEEP (other streets and LiDARs; `calib sim` logs, made on first use)")
    ap.add_argument("--turn-sweep", action="store_true",
                    help="also the drives of TURN_SWEEP (weaving: the rotation the rig's turns give; made on first use)")
    ap.add_argument("--untimed-sweep", action="store_true",
                    help="also the drives of UNTIMED_SWEEP, with and without their points' times (made on first use)")
    ap.add_argument("--ego-body-sweep", action="store_true",
                    help="also the drives of EGO_BODY_SWEEP, without and with the ego vehicle's body in view (made on "
                         "first use)")
    args = ap.parse_args()
    from calib.model.api import load_estimator

    estimator = load_estimator(args.weights)
    logs = [tuple(Path(x) for x in s.split(":")) for s in args.logs] if args.logs else default_logs()
    if args.seed_sweep:
        logs += seed_sweep_logs()
    if args.turn_sweep:
        logs += turn_sweep_logs()
    if args.untimed_sweep:
        logs += untimed_sweep_logs()
    if args.ego_body_sweep:
        logs += ego_body_sweep_logs()
    overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    config = RunConfig.from_dict({"max_frames": args.max_frames, **overrides})
    if overrides:
        print(f"RunConfig overrides: {overrides}", flush=True)
    rows = []
    memory = TreeMemory()
    for log, gt_path in logs:
        for topic, T_gt in ground_truth(gt_path).items():
            for label, prior in priors(T_gt, "none" if args.no_prior_only else args.priors):
                try:
                    rows.append(bench_one(log, topic, T_gt, prior, label, estimator, config))
                except Exception as err:  # a benchmark reports failures as rows
                    rows.append({"log": log.stem, "camera": topic, "prior": label,
                                 "error": f"{type(err).__name__}: {err}"})
                print(_fmt(rows[-1]), flush=True)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    tree_mb = memory.stop()
    print()
    print("| log | camera | prior | frames | net median (deg / m) | fused (deg / m) | final (deg / m) | refined from | verdict "
          "| stated 1-sigma (deg / m) | s/frame |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(_fmt(r))
    print()
    print(verdict_table(rows))
    print()
    print(latency_summary(rows))
    print(prior_heading_summary(rows))
    print(motion_summary(rows))
    if args.sweep_table:
        print()
        print(sweep_table(rows))
    if args.basin_table:
        print()
        print(basin_table(rows))
    if args.heading_table:
        print()
        print(heading_table(rows))
    print(f"\npeak RSS {peak_mb:.0f} MB (this process); peak PSS with its workers {tree_mb:.0f} MB; machine: {sys.platform}, {len(__import__('os').sched_getaffinity(0))} cores")
    if not args.no_end_to_end:
        print()
        for log, _ in logs[:1] if args.end_to_end is None else [(Path(p), None) for p in args.end_to_end]:
            print(end_to_end(log, args.max_frames, args.weights), flush=True)


def end_to_end(log: Path, max_frames: int, weights: str | None) -> str:
    """`calib run LOG` in a fresh process, as a user runs it (start-up, model load, reading, every stage,
    report.md, run.rrd, calibration.yaml), timed from launch to exit; the table's s/frame is run_camera's."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "calib.cli", "run", str(log), "--max-frames", str(max_frames), "--out", tmp]
        cmd += ["--weights", weights] if weights else []
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True)
        dt = time.perf_counter() - t0
        if done.returncode not in (0, 2):
            return f"end to end, {log.name}: exit {done.returncode}: {done.stderr.strip()[-300:]}"
        n = yaml.safe_load((Path(tmp) / "calibration.yaml").read_text())["quality"]["frames_total"]
    return (f"end to end (`calib run {log.name}`, a fresh process, launch to exit): {dt:.1f} s for {n} frames, "
            f"{dt / max(n, 1):.2f} s per frame, {log.stat().st_size / 1e6:.0f} MB log")


def latency_summary(rows: list[dict]) -> str:
    """Where calib.latency_check measured the camera's latency (the frames' speeds differ) and where it applied
    one: elsewhere it only added a note, and the run's answer and verdict are what they would be without it."""
    ran = [r for r in rows if "error" not in r and r.get("latency") is not None]
    measured = [r for r in ran if r["latency"].measured]
    applied = [r for r in ran if r["latency_applied_ms"]]
    line = f"camera latency (calib/latency_check.py): measured on {len(measured)} of {len(ran)} runs, applied on {len(applied)}"
    line += "".join(f"\n- {r['log']} ({r['prior']}): {r['latency'].describe()}, applied "
                    f"{r['latency_applied_ms']:.1f} ms" for r in measured)
    read = [r for r in ran if r["latency"].readout_measured]
    moved = [r for r in ran if r.get("readout_applied_ms")]
    line += (f"\nrolling shutter readout (calib/latency_check.py): measured on {len(read)} of {len(ran)} runs, applied "
             f"on {len(moved)}" + "".join(f"\n- {r['log']} ({r['prior']}): readout {r['readout_applied_ms']:.1f} ms "
                                          f"applied, {r['latency'].describe_readout()} left" for r in moved))
    if read:
        found = np.array([r["latency"].readout_ms for r in read])
        line += (f"\n- found (beyond the one applied): median {np.median(found):.1f} ms, range {found.min():.1f} to "
                 f"{found.max():.1f} ms")
    return line


def prior_heading_summary(rows: list[dict]) -> str:
    """Where stage 4 also started from the prior turned to the direction of travel (a prior beyond the
    refinement's reach of it: refine_starts.second_starts) and where that start gave the answer."""
    tried = [r for r in rows if r.get("prior_heading_tried")]
    kept = [r for r in tried if r["refined"] == "prior_heading"]
    return (f"prior heading start (calib/refine_starts.py): tried on {len(tried)} of {len(rows)} runs, the answer on "
            f"{len(kept)}" + "".join(f"\n- {r['log']} ({r['prior']}): {r['final_rot']:.3f} deg / {r['final_tr']:.3f} m "
                                     f"{r['verdict']}" + ("" if r["refined"] == "prior_heading" else
                                                          " (another start's answer)")
                                     for r in tried))


def motion_summary(rows: list[dict]) -> str:
    """Where the rig's turns gave a rotation (travel_check.rig_rotation): how far from the truth, and the answer."""
    got = [r for r in rows if r.get("motion") is not None]
    return (f"rotation from the rig's turns (calib/geometry/hand_eye.py): on {len(got)} of {len(rows)} runs" +
            "".join(f"\n- {r['log']} ({r['prior']}): {r['motion_rot']:.3f} deg off ({r['motion'].describe()}); "
                    f"the answer {r['final_rot']:.3f} deg / {r['final_tr']:.3f} m {r['verdict']} from {r['refined']}"
                    for r in got))


def sweep_table(rows: list[dict]) -> str:
    """Per no-prior run: the start sweep's winner, its inliers, the best start more than one step from it, the
    lead in units of the counts' noise sqrt(winner + rival), and where the answer ended."""
    out = ["| log | winner | inliers | best elsewhere | inliers | lead / sqrt(sum) | final (deg / m) | verdict |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        sw = r.get("sweep")
        if sw is None:
            continue
        lead = (sw.inliers - sw.runner_up) / max(np.sqrt(sw.inliers + sw.runner_up), 1e-9)
        out.append(f"| {r['log']} | {sw.label} | {sw.inliers} | {sw.runner_up_label or '-'} | {sw.runner_up} | "
                   f"{lead:.1f} | {r['final_rot']:.3f} / {r['final_tr']:.3f} | {r['verdict']} |")
    return "\n".join(out)


def basin_table(rows: list[dict]) -> str:
    """Per run whose edge answer was restarted (calib/basin_check.py): what the restarts found, the move to an
    optimum the frames clearly prefer (basin_move), the farthest optimum they cannot tell from the answer."""
    out = ["| log | prior | optima inside | moved (deg / m, lead) | tied optimum (deg / m, lead) | ties | "
           "final (deg / m) | stated 1-sigma (deg / m) | verdict |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        b = r.get("basin")
        if b is None:
            continue
        moved = "-" if b.moved is None else "{:.2f} / {:.3f}, {:.1f}".format(*delta_size(b.moved), b.moved_lead)
        tied = "-" if b.delta is None else f"{b.rot_deg:.2f} / {b.trans_m:.3f}, {b.lead_sigmas:.1f}"
        out.append(f"| {r['log']} | {r['prior']} | {b.compared} | {moved} | {tied} | {b.ties} | "
                   f"{r['final_rot']:.3f} / {r['final_tr']:.3f} | {r['sigma_rot']:.3f} / {r['sigma_tr']:.3f} | "
                   f"{r['verdict']} |")
    return "\n".join(out)


def heading_table(rows: list[dict]) -> str:
    """Per run: the answer against the direction of travel (travel_check.judge_heading; a FAIL beyond
    HEADING_FAIL_DEG, a note below it) beside its rotation error and stated 1-sigma."""
    out = ["| log | camera | prior | heading error (deg) | final (deg / m) | stated 1-sigma (deg / m) | verdict |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" not in r:
            out.append(f"| {r['log']} | {r['camera']} | {r['prior']} | {r['heading_deg']:.1f} | "
                       f"{r['final_rot']:.3f} / {r['final_tr']:.3f} | {r['sigma_rot']:.3f} / {r['sigma_tr']:.3f} | "
                       f"{r['verdict']} |")
    return "\n".join(out)


def _fmt(r: dict) -> str:
    if "error" in r:
        return f"| {r['log']} | {r['camera']} | {r['prior']} | - | {r['error']} | | | | | | |"
    return (f"| {r['log']} | {r['camera']} | {r['prior']} | {r['frames']} | {r['net_rot']:.2f} / {r['net_tr']:.3f} | "
            f"{r['fused_rot']:.3f} / {r['fused_tr']:.3f} | {r['final_rot']:.3f} / {r['final_tr']:.3f} | "
            f"{r['refined']} | {r['verdict']} | {r['sigma_rot']:.3f} / {r['sigma_tr']:.3f} | {r['s_per_frame']:.2f} |")


def priors(T_gt: np.ndarray, spec: str) -> list[tuple[str, np.ndarray | None]]:
    """[(label, prior)] from "none,10:0.3,1:0.05": DEG:M is a prior that far off the truth (seed 1)."""
    out = []
    for item in spec.split(","):
        if item == "none":
            out.append(("none", None))
        else:
            deg, m = (float(x) for x in item.split(":"))
            out.append((f"{deg:g}deg/{m:g}m", offset_prior(T_gt, deg, m, seed=1)))
    return out


if __name__ == "__main__":
    main()
