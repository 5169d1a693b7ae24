"""Synthetic drives on disk: ROS logs (through calib.io.write.write_log) and KITTI-odometry-style folders.

``make_log`` and ``make_dataset`` are the entry points the CLI (``calib sim``) wires. Every output comes
with its ground truth: a canonical calibration.yaml (calib.export.canonical) holding T_cam_lidar.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from calib.errors import InputError, OutputError
from calib.geometry.se3 import invert
from calib.sim.rig import Rig, get_rig
from calib.sim.sequence import simulate_drive
from calib.types import Frame

LOG_FORMATS = ("mcap-ros2", "mcap-ros1", "ros1-bag", "ros2-db3", "ros2-mcap")
_SUFFIX = {"mcap-ros2": ".mcap", "mcap-ros1": ".mcap", "ros1-bag": ".bag", "ros2-db3": "", "ros2-mcap": ""}


def _rig(camera: str | Rig, lidar_model: str | None) -> Rig:
    rig = camera if isinstance(camera, Rig) else get_rig(camera)
    if lidar_model:
        from calib.sim.lidar import get_lidar_model

        get_lidar_model(lidar_model)
        rig.lidar_model = lidar_model
    return rig


def gt_path_for(out_path: str | Path) -> Path:
    """Where the ground truth of a log goes: ``drive.mcap`` -> ``drive.gt.yaml`` (beside a bag folder too)."""
    p = Path(out_path)
    return p.with_name((p.stem if p.suffix else p.name) + ".gt.yaml")


def write_ground_truth(path: str | Path, frame: Frame, log: str = "", meta: dict | None = None,
                       camera_topic: str = "", lidar_topic: str = "") -> Path:
    """calibration.yaml (canonical, design.md) with the true T_cam_lidar and the camera of ``frame``."""
    from calib.export.canonical import CalibrationResult, write_calibration

    res = CalibrationResult(T_cam_lidar=frame.T_cam_lidar_gt, camera=frame.camera, camera_topic=camera_topic,
                            camera_frame_id=frame.image.frame_id, lidar_topic=lidar_topic,
                            lidar_frame_id=frame.cloud.frame_id, verdict="PASS",
                            reasons=["synthetic ground truth (calib.sim)"], method={"source": "calib.sim", **(meta or {})},
                            log=log, reprojection_rmse_px=0.0, heldout_rmse_px=0.0)
    return write_calibration(path, res)


def _keep_first(frames: Iterable[Frame], box: list) -> Iterator[Frame]:
    for f in frames:
        if not box:
            box.append(f)
        yield f


def make_log(out_path: str | Path, seed: int = 0, frames: int = 77, lidar_model: str | None = None,
             camera: str | Rig = "kitti_like", fmt: str = "mcap-ros2", time_offset_ms: float = 0.0,
             image_encoding: str = "rgb8", speed_mps: float = 8.0, motion_distortion: bool = True,
             column_scale: float = 1.0, camera_topic: str = "/camera/image_raw", lidar_topic: str = "/lidar/points",
             write_tf: bool = False, nthreads: int = 0, speed_swing_mps: float = 0.0,
             stamp_latency_ms: float = 0.0, weave_m: float | None = None, weave_period_s: float = 9.0,
             readout_ms: float = 0.0, point_times: bool = True, lidar_stamp: str = "forward",
             ego_body: str = "none") -> dict[str, Path]:
    """Simulate a drive and write it as a real log plus its ground truth; returns {"log", "ground_truth"}.

    camera: a rig preset (``kitti_like``, ``small``) or a Rig; lidar_model overrides the rig's LiDAR.
    time_offset_ms: camera exposure minus LiDAR-forward time (the stamps show it as gap_ns - 50 ms).
    stamp_latency_ms: the camera's stamps that much after its exposures (hidden: only the ground truth's
    meta says so); speed_swing_mps: the speed swings that far either side of speed_mps; weave_m / weave_period_s:
    the car's weave across its lane (default: a gentle one drawn per seed); readout_ms: a rolling shutter's
    readout time, first row to last (0: global shutter; the stamp is the middle row's exposure).
    write_tf: also write /tf_static base_link -> lidar and base_link -> camera frames (the true poses).
    point_times: False writes the clouds without their points' times (as KITTI's and nuScenes' are);
    lidar_stamp: where in its sweep each scan is stamped ("forward" or "end": calib.sim.sequence.simulate_drive);
    ego_body: "hood" draws the ego vehicle's body into the images' lower part (calib.sim.ego_body).
    """
    if fmt not in LOG_FORMATS:
        raise InputError(f"unknown log format {fmt!r}: use one of {', '.join(LOG_FORMATS)}")
    from calib.io.write import write_log

    out_path = Path(out_path)
    if _SUFFIX[fmt] and out_path.suffix != _SUFFIX[fmt]:
        raise InputError(f"{fmt} logs end in {_SUFFIX[fmt]}: name the output {out_path.stem}{_SUFFIX[fmt]}")
    if out_path.exists():
        raise OutputError(f"{out_path} exists: remove it or choose another name")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    rig = _rig(camera, lidar_model)
    cam_frame, lidar_frame = "camera_optical", "lidar"
    static_tf = None
    if write_tf:
        static_tf = {("base_link", lidar_frame): rig.T_vehicle_lidar, ("base_link", cam_frame): rig.T_vehicle_cam}
    first: list[Frame] = []
    drive = simulate_drive(seed, frames, rig, time_offset_ms, speed_mps, motion_distortion=motion_distortion,
                           column_scale=column_scale, camera_frame_id=cam_frame, lidar_frame_id=lidar_frame,
                           nthreads=nthreads, speed_swing_mps=speed_swing_mps, stamp_latency_ms=stamp_latency_ms,
                           weave_m=weave_m, weave_period_s=weave_period_s, readout_ms=readout_ms,
                           lidar_stamp=lidar_stamp, ego_body=ego_body)
    if not point_times:
        drive = (replace(f, cloud=replace(f.cloud, time_s=None)) for f in drive)
    write_log(out_path, _keep_first(drive, first), fmt, camera_topic=camera_topic, lidar_topic=lidar_topic,
              image_encoding=image_encoding, static_tf=static_tf, write_camera_info=True)
    meta = {"seed": int(seed), "frames": int(frames), "rig": rig.name, "lidar_model": rig.lidar_model,
            "time_offset_ms": float(time_offset_ms), "speed_mps": float(speed_mps),
            "motion_distortion": bool(motion_distortion)}
    if speed_swing_mps or stamp_latency_ms or weave_m is not None:  # (absent otherwise: older logs' ground truth)
        meta.update(speed_swing_mps=float(speed_swing_mps), stamp_latency_ms=float(stamp_latency_ms))
    if readout_ms:
        meta.update(readout_ms=float(readout_ms))
    if weave_m is not None:
        meta.update(weave_m=float(weave_m), weave_period_s=float(weave_period_s))
    if not point_times:
        meta.update(point_times=False)
    if lidar_stamp != "forward":
        meta.update(lidar_stamp=lidar_stamp)
    if ego_body != "none":
        meta.update(ego_body=ego_body)
    gt = write_ground_truth(gt_path_for(out_path), first[0], out_path.name, meta, camera_topic, lidar_topic)
    return {"log": out_path, "ground_truth": gt}


def _kitti_line(name: str, M: np.ndarray) -> str:
    return name + ": " + " ".join(f"{v:.12e}" for v in np.asarray(M, float).reshape(-1)) + "\n"


def write_kitti_sequence(root: str | Path, sequence: int, frames: Iterable[Frame]) -> Path:
    """KITTI odometry layout under ``root``: sequences/XX/{image_2/NNNNNN.png, velodyne/NNNNNN.bin
    (float32 x y z intensity), calib.txt (P0..P3 = [K | 0], Tr = T_cam_lidar 3x4), times.txt, poses.txt},
    poses/XX.txt (camera pose in the first camera frame, 3x4 row-major per line) and the ground truth
    sequences/XX/calibration.yaml (with the distortion, which calib.txt cannot hold)."""
    seq = Path(root) / "sequences" / f"{sequence:02d}"
    (seq / "image_2").mkdir(parents=True, exist_ok=True)
    (seq / "velodyne").mkdir(parents=True, exist_ok=True)
    poses, times, first = [], [], None
    for f in frames:
        if first is None:
            first = f
        cv2.imwrite(str(seq / "image_2" / f"{f.index:06d}.png"), f.image.pixels[..., ::-1])
        xyzi = np.concatenate([f.cloud.xyz, f.cloud.intensity[:, None]], axis=1).astype("<f4")
        xyzi.tofile(seq / "velodyne" / f"{f.index:06d}.bin")
        poses.append((invert(first.meta["T_world_cam"]) @ f.meta["T_world_cam"])[:3].reshape(-1))
        times.append((f.cloud.stamp_ns - first.cloud.stamp_ns) * 1e-9)
    if first is None:
        raise InputError("no frames to write: ask for at least one frame")
    P = np.hstack([first.camera.K, np.zeros((3, 1))])
    with open(seq / "calib.txt", "w") as fh:
        for k in range(4):
            fh.write(_kitti_line(f"P{k}", P))
        fh.write(_kitti_line("Tr", first.T_cam_lidar_gt[:3]))
    np.savetxt(seq / "times.txt", np.array(times), fmt="%.6e")
    (Path(root) / "poses").mkdir(exist_ok=True)
    for p in (seq / "poses.txt", Path(root) / "poses" / f"{sequence:02d}.txt"):
        np.savetxt(p, np.array(poses), fmt="%.12e")
    write_ground_truth(seq / "calibration.yaml", first, f"sequences/{sequence:02d}", first.meta.get("sim", {}))
    return seq


def make_dataset(out_dir: str | Path, seed: int = 0, sequences: int = 1, frames: int = 77,
                 lidar_model: str | None = None, camera: str | Rig = "kitti_like", time_offset_ms: float = 0.0,
                 speed_mps: float = 8.0, motion_distortion: bool = True, column_scale: float = 1.0,
                 nthreads: int = 0) -> Path:
    """A KITTI-odometry-style folder of ``sequences`` drives (sequence k uses seed ``seed + k``)."""
    out = Path(out_dir)
    if (out / "sequences").exists():
        raise OutputError(f"{out}/sequences exists: remove it or choose another folder")
    rig = _rig(camera, lidar_model)
    for k in range(int(sequences)):
        write_kitti_sequence(out, k, simulate_drive(seed + k, frames, rig, time_offset_ms, speed_mps,
                                                    motion_distortion=motion_distortion, column_scale=column_scale,
                                                    nthreads=nthreads))
    (out / "sim.json").write_text(json.dumps({"seed": seed, "sequences": sequences, "frames": frames,
                                              "rig": rig.name, "lidar_model": rig.lidar_model,
                                              "time_offset_ms": time_offset_ms}, indent=1))
    return out


def read_kitti_frame(seq_dir: str | Path, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(image RGB (H,W,3) u8, xyzi (N,4) f32, P2 (3,4), Tr (4,4)) of one frame of a KITTI-style sequence."""
    seq = Path(seq_dir)
    img = cv2.imread(str(seq / "image_2" / f"{index:06d}.png"))
    if img is None:
        raise InputError(f"{seq}/image_2/{index:06d}.png missing: check the sequence folder")
    xyzi = np.fromfile(seq / "velodyne" / f"{index:06d}.bin", dtype="<f4").reshape(-1, 4)
    rows = {ln.split(":")[0]: np.array(ln.split(":")[1].split(), float) for ln in open(seq / "calib.txt") if ":" in ln}
    Tr = np.vstack([rows["Tr"].reshape(3, 4), [0, 0, 0, 1]])
    return img[..., ::-1].copy(), xyzi, rows["P2"].reshape(3, 4), Tr
