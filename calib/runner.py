"""`calib run` glue: resolve topics and the prior, load the network, run each camera, write every output.

Kept apart from pipeline.py so the pipeline reads as the list of stages and this file owns files,
progress display and exit codes.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import yaml

from calib.errors import InputError, OutputError, PipelineError
from calib.export.atomic import atomic_write_text
from calib.pipeline import START_LABELS, CameraRun, RunConfig, deviation, run_camera
from calib.refine_starts import NETWORK_FREE_STARTS
from calib.rolling_shutter import MAX_READOUT_MS

EXIT_FAIL_VERDICT = 2
MAX_GIVEN_LATENCY_MS = 1000.0  # a --camera-latency-ms beyond this is a unit mistake (seconds, microseconds)


def _progress_factory(console):
    """A rich progress bar over frames with ETA; returns (callback, context manager)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   TextColumn("ETA"), TimeRemainingColumn(), TextColumn("{task.fields[note]}"), console=console,
                   transient=False)
    return bar


def _camera_name(topic: str) -> str:
    parts = [p for p in topic.strip("/").split("/") if p not in ("image_raw", "image", "compressed", "image_rect",
                                                                 "image_color", "image_rect_color")]
    return "_".join(parts) or "camera"


def load_config(path: str | None, max_frames: int, camera_latency_ms: float | None = None,
                readout_ms: float | None = None) -> RunConfig:
    """--config's settings, with the flags that set one (--max-frames; --camera-latency-ms, --readout-ms where
    given)."""
    values = {}
    if path:
        try:
            values = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as err:
            raise InputError(f"--config {path}: cannot read it ({err}); give a YAML mapping of pipeline settings") from err
        if not isinstance(values, dict):
            raise InputError(f"--config {path}: expected a YAML mapping of pipeline settings")
    values.setdefault("max_frames", max_frames)
    if camera_latency_ms is not None:
        if not np.isfinite(camera_latency_ms) or abs(camera_latency_ms) > MAX_GIVEN_LATENCY_MS:
            raise InputError(f"--camera-latency-ms {camera_latency_ms:g}: give the camera's stamps minus its exposures "
                             f"in milliseconds, within +-{MAX_GIVEN_LATENCY_MS:g}")
        values["camera_latency_ms"] = float(camera_latency_ms)
    if readout_ms is not None:
        values["readout_ms"] = readout_ms
    readout = values.get("readout_ms", 0.0)
    if not isinstance(readout, (int, float)) or not np.isfinite(readout) or abs(readout) > MAX_READOUT_MS:
        flag = "--readout-ms" if readout_ms is not None else f"--config {path}: readout_ms"
        raise InputError(f"{flag} {readout}: give the rolling shutter's readout (first row to last) in "
                         f"milliseconds, within +-{MAX_READOUT_MS:g} (0: a global shutter; negative: the bottom row first)")
    return RunConfig.from_dict(values)


def build_calibration(run: CameraRun, log_name: str, method: dict):
    from calib.export.canonical import CalibrationResult

    frame = run.all_frames[0]
    v = run.verdict
    if run.refine_start != "fused":  # the network's answer lost to a second start refined on image edges
        network = ("network (not used)" if run.refine_start in NETWORK_FREE_STARTS else
                   "network (rotation start only)")
        method = {**method, "stages": [network, f"refine from {START_LABELS[run.refine_start]}"]}
    if run.joint:  # edges and NID disagreed: the answer is their joint optimum
        method = {**method, "stages": [*method["stages"], "joint refine (edges + NID)"]}
    return CalibrationResult(
        T_cam_lidar=run.T_final, camera=frame.camera, camera_topic=run.camera_topic,
        camera_frame_id=frame.image.frame_id, lidar_topic=run.lidar_topic, lidar_frame_id=frame.cloud.frame_id,
        covariance_6x6=run.covariance, verdict=v.verdict, reasons=list(v.reasons), frames_total=v.frames_total,
        frames_used=v.frames_used, inlier_ratio=v.inlier_ratio, reprojection_rmse_px=v.reprojection_rmse_px,
        heldout_rmse_px=v.heldout_rmse_px, method=method, log=log_name,
    )


def method_record(estimator, weights, config: RunConfig) -> dict:
    """calibration.yaml's ``method``: the weights by name and by the sha256 of the file that was loaded
    (so a result can be traced to the exact weights), the stages and the resolved config."""
    return {"weights": getattr(estimator, "weights_name", "") or str(weights),
            "sha256": getattr(estimator, "sha256", ""),
            "stages": ["network", "fuse"] + (["refine"] if config.refine else []),
            "config": dataclasses.asdict(config)}


def write_outputs(out_dir: Path, run: CameraRun, calibration, config: RunConfig, write_rerun: bool,
                  camera_name: str, log_name: str) -> None:
    """Every file of a camera's run; calibration.yaml last so its presence means the rest is there.

    run.rrd is written on a forked process while this one writes the report (both are mostly
    single-threaded projection and encoding: 3.6 s and 2.7 s for 50 frames, one after the other before)."""
    from calib.export.canonical import write_calibration
    from calib.frame_workers import TaskPool, process_count
    from calib.report import frames_csv, write_report

    def rerun_file() -> None:
        from calib.viz.rerun import log_run

        log_run(out_dir / "run.rrd", run, camera_name)

    workers = min(2, process_count(config.workers)) if write_rerun else 1  # no fork for nothing to write
    with TaskPool({"rerun": rerun_file}, workers, torch_threads_one=False) as pool:
        if write_rerun:
            pool.submit("rerun")
        atomic_write_text(out_dir / "frames.csv", frames_csv(run))
        resolved = {"pipeline": dataclasses.asdict(config), "method": calibration.method, "sync": run.sync_stats}
        atomic_write_text(out_dir / "config.yaml", yaml.safe_dump(_plain(resolved), sort_keys=False))
        write_report(out_dir, run, calibration, log_name, run.notes + [f"sync: {run.sync_stats.get('summary', '')}"])
        pool.collect()
    write_calibration(out_dir / "calibration.yaml", calibration)


def _plain(v):
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _camera_topics(log_path: str, camera: str | None) -> list[str | None]:
    if camera != "all":
        return [camera]
    from calib.io import open_log

    with open_log(log_path) as log:
        topics = log.topics_of_type("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
    if not topics:
        raise InputError(f"{log_path}: no Image or CompressedImage topic to calibrate")
    return topics


def _prior(spec, log_path, camera_topic, lidar_topic):
    from calib.prior import resolve_prior

    if spec != "tf":
        return resolve_prior(spec)
    from calib.io import open_log, plan_sync, read_static_transforms

    with open_log(log_path) as log:
        plan = plan_sync(log, camera_topic, lidar_topic)
        return resolve_prior("tf", lambda: read_static_transforms(log), plan.lidar_frame_id, plan.camera_frame_id)


def run_from_cli(log: str, camera, lidar, intrinsics, init, max_frames, weights, device, out_dir, write_rerun,
                 spawn, config_path, receive_time, sync_tolerance_ms=None, camera_latency_ms=None, readout_ms=None) -> int:
    """`calib run`; returns the exit code (0 PASS/WARN, 2 FAIL)."""
    import sys

    from rich.console import Console
    from rich.table import Table

    console = Console(stderr=True, width=None if sys.stderr.isatty() else 140)
    log_path = str(log)
    if not Path(log_path).exists():
        raise InputError(f"{log_path}: no such log file or folder")
    log_name = Path(log_path.rstrip("/")).name
    base_out = Path(out_dir) if out_dir else Path("calib_out") / Path(log_name).stem
    _check_writable(base_out)
    config = load_config(config_path, max_frames, camera_latency_ms, readout_ms)
    if init not in (None, "tf"):  # a bad prior should fail before the network loads
        _prior(init, log_path, None, lidar)

    from calib.model.api import load_estimator

    t0 = time.perf_counter()
    estimator = load_estimator(weights, device=device)
    topics = _camera_topics(log_path, camera)
    results, failed = [], []
    for topic in topics:
        prior_T = _prior(init, log_path, topic, lidar)
        name = _camera_name(topic) if topic else None
        with _progress_factory(console) as bar:
            task = bar.add_task(f"{topic or 'camera'}", total=config.max_frames, note="")

            def progress(done, total, note, _task=task):
                bar.update(_task, completed=done, total=max(total, done), note=note)

            tol = None if sync_tolerance_ms is None else int(sync_tolerance_ms * 1e6)
            try:
                run = run_camera(log_path, topic, lidar, intrinsics, prior_T, estimator, config, progress,
                                 receive_time, tol)
            except PipelineError as err:
                if len(topics) == 1:
                    raise
                failed.append(f"{topic}: {err}")  # one camera failing must not lose the others
                console.print(f"{topic}: no calibration: {err}")
                continue
            bar.update(task, total=len(run.all_frames), completed=len(run.all_frames), note=f"done: {run.verdict.verdict}")
        name = name or _camera_name(run.camera_topic)
        cam_out = base_out / name if len(topics) > 1 else base_out
        if prior_T is not None:
            dr, dt = deviation(prior_T, run.T_final)
            run.notes.append(f"distance from the --init prior: {dr:.2f} deg, {dt:.3f} m")
        used = dataclasses.replace(config, camera_latency_ms=run.camera_latency_ms,  # where measured, the ones applied
                                   readout_ms=run.readout_ms)
        calibration = build_calibration(run, log_name, method_record(estimator, weights, used))
        write_outputs(cam_out, run, calibration, used, write_rerun, name, log_name)
        # the summary needs the answer only: the run's frames (images, clouds) go now, not after every camera
        results.append((SimpleNamespace(camera_topic=run.camera_topic, T_final=run.T_final,
                                        confirmation=run.verdict.confirmation), calibration, cam_out, prior_T))
        del run  # (the next run_camera hands the freed memory back to the OS)

    table = Table(title=f"calib run {log_name} ({time.perf_counter() - t0:.1f} s)")
    for col in ("camera", "camera in LiDAR: xyz (m)", "rpy (deg)", "1-sigma (deg / cm)", "verdict", "output"):
        table.add_column(col)
    from calib.geometry.se3 import rpy_from_R

    worst = 0
    for run, cal, cam_out, prior_T in results:
        T = np.linalg.inv(run.T_final)  # the camera's pose in the LiDAR frame reads best
        sr, st = cal.rotation_sigma_deg.max(), 100 * cal.translation_sigma_m.max()
        table.add_row(run.camera_topic, " ".join(f"{x:.3f}" for x in T[:3, 3]),
                      " ".join(f"{x:.2f}" for x in np.degrees(rpy_from_R(T[:3, :3]))), f"{sr:.2f} / {st:.1f}",
                      cal.verdict, str(cam_out))
        if prior_T is not None:
            dr, dt = deviation(prior_T, run.T_final)
            console.print(f"{run.camera_topic}: {dr:.2f} deg and {dt:.3f} m from the --init prior")
        for reason in cal.reasons:
            console.print(f"  - {reason}")
        if run.confirmation:  # a PASS of an answer the network did not give: why
            console.print(f"  - PASS: {run.confirmation}")
        worst = max(worst, {"PASS": 0, "WARN": 0, "FAIL": EXIT_FAIL_VERDICT}[cal.verdict])
    if not results:
        raise PipelineError("no camera could be calibrated: " + "; ".join(failed))
    for line in failed:
        console.print(f"[bold red]no calibration[/] for {line}")
        worst = max(worst, 1)
    console.print(table)
    if spawn:
        from calib.viz.rerun import view_run

        view_run(results[0][2])
    return worst


def _check_writable(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".calib_write_probe"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise OutputError(f"cannot write to {folder}: {err.strerror}; pass --out to a writable folder") from err


__all__ = ["run_from_cli", "PipelineError"]
