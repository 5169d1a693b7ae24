"""Rerun recording of a run (run.rrd): the only module in calib that imports rerun.

Entity tree (what a user sees and toggles):

    world/lidar                      the scan, coloured by intensity (static)
    world/lidar/camera               Transform3D = T_lidar_cam (fused result) + Pinhole: the frustum in the cloud
    frames/<camera>/image            JPEG of each frame, on the ``frame`` timeline
    frames/<camera>/image/<overlay>  LiDAR points projected under each transform (initial, estimate, fused,
                                     refined), coloured by depth; OpenCV distortion, z-buffer culled
    frames/<camera>/image/correspondences   the network's 2D matches, coloured by weight
    plots/{rotation_deviation_deg, translation_deviation_m, inliers, rmse_px}   per-frame Scalars

Points are projected here with OpenCV (calib.geometry.camera) because Rerun's Pinhole ignores distortion.
The file is written to a hidden temp name beside the target and renamed on ``close()``.
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from calib.errors import InputError, OutputError
from calib.export.atomic import commit_temp, temp_path_beside
from calib.geometry import se3
from calib.geometry.camera import folds_back, project_lidar
from calib.geometry.visibility import zbuffer_visible
from calib.refine_kernel import camera_code, visible_in_image
from calib.types import CameraModel

log = logging.getLogger(__name__)
SCALARS = ("rotation_deviation_deg", "translation_deviation_m", "inliers", "rmse_px")
OVERLAY_ORDER = ("initial", "estimate", "fused", "refined", "intensity_check", "basin_check")


def entity_name(name: str) -> str:
    """A topic or frame name as one entity-path part: '/cam/image_raw' -> 'cam_image_raw'."""
    s = re.sub(r"[^A-Za-z0-9_\-]+", "_", name).strip("_")
    return s or "camera"


def colormap(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(N,) values -> (N, 3) uint8 RGB, turbo colormap over [lo, hi] (clipped)."""
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if values.size == 0:
        return np.zeros((0, 3), np.uint8)
    span = hi - lo if hi > lo else 1.0
    idx = np.clip((values - lo) / span * 255.0, 0, 255).astype(np.uint8).reshape(-1, 1)
    return cv2.applyColorMap(idx, cv2.COLORMAP_TURBO).reshape(-1, 3)[:, ::-1].copy()


def encode_jpeg(image_rgb: np.ndarray, quality: int = 85) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG bytes (a 50-frame run stays a few MB instead of hundreds)."""
    img = np.asarray(image_rgb)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"image must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(img[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise OutputError("JPEG encoding of a frame failed")
    return buf.tobytes()


def has_display() -> bool:
    """True where a viewer window can open (Linux needs X11 or Wayland; macOS and Windows always can)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def visible_projection(T_cam_lidar: np.ndarray, xyz_lidar: np.ndarray, camera: CameraModel,
                       min_depth: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (M, 2) and depths (M,) of the LiDAR points that land in the image and are not hidden behind
    nearer points (z-buffer), under T_cam_lidar."""
    if folds_back(camera):  # with project_lidar's fold-back guard
        uv, depth, inside = project_lidar(T_cam_lidar, xyz_lidar, camera, min_depth=min_depth)
        uv, depth = uv[inside], depth[inside]
        keep = zbuffer_visible(uv, depth, camera.width, camera.height)
        return uv[keep], depth[keep]
    # the same in one compiled pass (4 overlays x 50 frames x 200k points: 1.5 s in numpy, 0.75 s with only
    # the projection compiled)
    uv, depth, keep = visible_in_image(np.asarray(T_cam_lidar, np.float64), np.asarray(xyz_lidar, np.float64),
                                       camera.K, *camera_code(camera), camera.width, camera.height, float(min_depth))
    return uv[keep], depth[keep]


class RerunRecorder:
    """Writes run.rrd. Methods mirror NullRecorder; call ``close()`` (or use ``with``) to finish the file.

    path: final .rrd path. max_overlay_points: points kept per overlay and frame (a random, seeded subset;
    3000 points x 4 overlays x 50 frames x 12 bytes is ~7 MB). jpeg_quality: 1..100.
    """

    def __init__(self, path: str | os.PathLike, application_id: str = "calib", spawn: bool = False,
                 recording_id: str | None = None, max_overlay_points: int = 3000, max_lidar_points: int = 200_000,
                 jpeg_quality: int = 80, point_radius_px: float = 1.5):
        self.path = Path(path)
        self.max_overlay_points = int(max_overlay_points)
        self.max_lidar_points = int(max_lidar_points)
        self.jpeg_quality = int(jpeg_quality)
        self.point_radius_px = float(point_radius_px)
        # rerun writes to the temp file; it must end in .rrd for rerun's own tooling to recognise it.
        self._tmp = temp_path_beside(self.path)
        self._tmp_rrd = self._tmp.with_name(self._tmp.name + ".rrd")
        os.replace(self._tmp, self._tmp_rrd)
        self._rec = rr.RecordingStream(application_id, recording_id=recording_id)
        sinks: list[Any] = [rr.FileSink(str(self._tmp_rrd))]
        self.spawned = False
        if spawn and not has_display():
            log.warning("--spawn: no display, so no viewer; the recording is still written to %s", self.path)
        elif spawn:
            try:
                self._rec.spawn(connect=False)
                sinks.append(rr.GrpcSink())
                self.spawned = True
            except Exception as err:  # a viewer that cannot start must not stop the run
                log.warning("--spawn: the Rerun viewer did not start (%s); writing %s only", err, self.path)
        self._rec.set_sinks(*sinks)
        # LiDAR convention: x forward, z up (right-handed), so the 3D view opens the right way up.
        self._rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._cameras: dict[str, str] = {}  # camera entity name -> 3D entity path
        self._overlays: dict[str, set[str]] = {}  # camera entity -> overlay names ever logged
        self._closed = False
        self._send_blueprint()

    # ----------------------------------------------------------------------------------- layout

    def _send_blueprint(self) -> None:
        cams = list(self._cameras) or ["camera"]
        image_views = [rrb.Spatial2DView(origin=f"frames/{c}/image", name=f"{c}: LiDAR on image") for c in cams]
        plots = rrb.Grid(*[rrb.TimeSeriesView(origin=f"plots/{s}", name=s) for s in SCALARS])
        blueprint = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(*image_views, plots, row_shares=[3] * len(image_views) + [2]),
                rrb.Spatial3DView(origin="world", name="LiDAR + camera frustum"),
                column_shares=[3, 2],
            ),
            collapse_panels=False,
        )
        self._rec.send_blueprint(blueprint, make_active=True, make_default=True)

    # ----------------------------------------------------------------------------------- logging

    def _camera_entity(self, camera_name: str) -> str:
        name = entity_name(camera_name)
        if name not in self._cameras:
            self._cameras[name] = "world/lidar/camera" if not self._cameras else f"world/lidar/camera_{name}"
            self._send_blueprint()
        return name

    def log_lidar(self, xyz: np.ndarray, intensity: np.ndarray | None = None) -> None:
        """One scan (N, 3) in the LiDAR frame, static, coloured by intensity (or by range without it)."""
        xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
        values = np.linalg.norm(xyz, axis=1) if intensity is None else np.asarray(intensity, np.float32).reshape(-1)
        if values.shape[0] != xyz.shape[0]:
            raise InputError(f"intensity has {values.shape[0]} values for {xyz.shape[0]} points")
        if xyz.shape[0] > self.max_lidar_points:
            idx = np.random.default_rng(0).choice(xyz.shape[0], self.max_lidar_points, replace=False)
            xyz, values = xyz[idx], values[idx]
        lo, hi = (np.percentile(values, [1, 99]) if values.size else (0.0, 1.0))
        self._rec.log("world/lidar", rr.Points3D(xyz, colors=colormap(values, lo, hi), radii=0.03), static=True)

    def log_camera(self, camera_name: str, camera: CameraModel, T_cam_lidar: np.ndarray) -> None:
        """The camera in the cloud: Transform3D (camera -> LiDAR, i.e. T_lidar_cam) + Pinhole (optical, RDF)."""
        T_lidar_cam = se3.invert(se3.check_rigid(T_cam_lidar, "T_cam_lidar"))
        path = self._cameras[self._camera_entity(camera_name)]
        self._rec.log(path, rr.Transform3D(translation=T_lidar_cam[:3, 3], mat3x3=T_lidar_cam[:3, :3]), static=True)
        self._rec.log(path, rr.Pinhole(image_from_camera=camera.K, resolution=[camera.width, camera.height],
                                       camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=1.0), static=True)

    def _subsample(self, n: int, seed: int) -> np.ndarray:
        if n <= self.max_overlay_points:
            return np.arange(n)
        return np.sort(np.random.default_rng(seed).choice(n, self.max_overlay_points, replace=False))

    def log_frame(self, frame_index: int, camera_name: str, image_rgb: np.ndarray, camera: CameraModel,
                  xyz_lidar: np.ndarray, overlays: dict[str, np.ndarray],
                  correspondences: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """One frame on the ``frame`` timeline: the JPEG image, the cloud projected under each overlay
        transform (name -> T_cam_lidar 4x4), coloured by depth, and the network's (uv (M, 2), weight (M,)).

        An overlay or the correspondences missing from a frame are cleared for it, so the viewer never shows
        the previous frame's points on this frame's image.
        """
        image_rgb = np.asarray(image_rgb)
        if image_rgb.shape[:2] != (camera.height, camera.width):
            raise InputError(f"frame {frame_index}: image is {image_rgb.shape[1]}x{image_rgb.shape[0]} but the "
                             f"camera model is {camera.width}x{camera.height}; pass the matching CameraModel")
        cam = self._camera_entity(camera_name)
        base = f"frames/{cam}/image"
        self._rec.set_time("frame", sequence=int(frame_index))
        self._rec.log(base, rr.EncodedImage(contents=encode_jpeg(image_rgb, self.jpeg_quality),
                                            media_type="image/jpeg"))
        xyz = np.asarray(xyz_lidar, dtype=np.float64).reshape(-1, 3)
        # One depth scale per frame for every overlay, so colours compare across overlays.
        rng_m = np.linalg.norm(xyz, axis=1)
        lo, hi = (np.percentile(rng_m, [2, 98]) if rng_m.size else (0.0, 1.0))
        logged = self._overlays.setdefault(cam, set())
        names = sorted(overlays, key=lambda n: (OVERLAY_ORDER.index(n) if n in OVERLAY_ORDER else 99, n))
        for name in names:
            uv, depth = visible_projection(overlays[name], xyz, camera)
            keep = self._subsample(uv.shape[0], seed=int(frame_index))
            self._rec.log(f"{base}/{entity_name(name)}",
                          rr.Points2D(uv[keep].astype(np.float32), colors=colormap(depth[keep], lo, hi),
                                      radii=self.point_radius_px))
        current = {entity_name(n) for n in overlays}
        if correspondences is not None:
            uv_c, w = (np.asarray(a, dtype=np.float64) for a in correspondences)
            uv_c = uv_c.reshape(-1, 2)
            w = w.reshape(-1)
            if w.shape[0] != uv_c.shape[0]:
                raise InputError(f"correspondences: {uv_c.shape[0]} pixels but {w.shape[0]} weights")
            colors = np.stack([(1 - np.clip(w, 0, 1)) * 255, np.clip(w, 0, 1) * 255, np.full_like(w, 40)], 1)
            self._rec.log(f"{base}/correspondences", rr.Points2D(uv_c.astype(np.float32),
                                                                 colors=colors.astype(np.uint8),
                                                                 radii=self.point_radius_px + 1.0))
            current.add("correspondences")
        for stale in logged - current:
            self._rec.log(f"{base}/{stale}", rr.Clear(recursive=False))
        logged |= current

    def log_frame_scalars(self, frame_index: int, rot_dev_deg: float, trans_dev_m: float, inliers: int,
                          rmse_px: float) -> None:
        """Per-frame deviation of the frame's estimate from the fused result (deg, m), PnP inliers, RMSE (px).
        Non-finite values (a failed frame) are skipped so the plots show a gap."""
        self._rec.set_time("frame", sequence=int(frame_index))
        for name, value in zip(SCALARS, (rot_dev_deg, trans_dev_m, inliers, rmse_px), strict=True):
            if value is not None and np.isfinite(value):
                self._rec.log(f"plots/{name}", rr.Scalars(float(value)))

    def close(self) -> Path:
        """Flush, close the file and rename it onto ``path`` (atomic). Safe to call twice."""
        if self._closed:
            return self.path
        self._closed = True
        self._rec.flush()
        self._rec.disconnect()
        return commit_temp(self._tmp_rrd, self.path)

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def log_run(path: str | os.PathLike, run: Any, camera_name: str, spawn: bool = False, **kwargs: Any) -> Path:
    """Write a whole camera run (calib.pipeline.CameraRun, read by attribute) to ``path`` and return it.

    Logs the first frame's scan, the camera at the final answer (T_final: refined when accepted, else
    fused), and per frame the image with the initial / estimate / fused / refined overlays (and, where the
    bias check warned, its NID optimum: ``intensity_check``; where the basin check found an optimum image
    edges fit as well as the answer, that optimum: ``basin_check``), the inlier
    correspondences with their weights, and the frame's deviation from the final answer, inliers and RMSE.
    """
    frames = list(run.all_frames)
    estimates = {e.index: e for e in run.estimates}
    T_final = np.asarray(run.T_final, dtype=np.float64)
    shared: dict[str, np.ndarray] = {}
    if run.T_init is not None:
        shared["initial"] = np.asarray(run.T_init, dtype=np.float64)
    if run.fusion is not None:
        shared["fused"] = np.asarray(run.fusion.T_cam_lidar, dtype=np.float64)
    if run.refine is not None and getattr(run.refine, "accepted", False):
        shared["refined"] = np.asarray(run.refine.T_cam_lidar, dtype=np.float64)
    check = getattr(run, "intensity_check", None)
    if check is not None and getattr(check, "warned", False):  # NID's optimum, to compare by eye
        shared["intensity_check"] = se3.perturb(T_final, np.asarray(check.delta, dtype=np.float64))
    basin = getattr(run, "basin", None)
    if basin is not None and getattr(basin, "T_other", None) is not None:  # an optimum edges fit as well
        shared["basin_check"] = np.asarray(basin.T_other, dtype=np.float64)
    with RerunRecorder(path, spawn=spawn, **kwargs) as rec:
        if frames:
            rec.log_lidar(frames[0].cloud.xyz, frames[0].cloud.intensity)
            rec.log_camera(camera_name, frames[0].camera, T_final)
        for frame in frames:
            est = estimates.get(frame.index)
            overlays = dict(shared)
            correspondences = None
            if est is not None:
                overlays["estimate"] = np.asarray(est.T_cam_lidar, dtype=np.float64)
                correspondences = (est.uv, est.weights)
            rec.log_frame(frame.index, camera_name, frame.image.pixels, frame.camera, frame.cloud.xyz, overlays,
                          correspondences)
            if est is None:
                rec.log_frame_scalars(frame.index, float("nan"), float("nan"), float("nan"), float("nan"))
                continue
            d = se3.delta_between(T_final, np.asarray(est.T_cam_lidar, dtype=np.float64))
            rec.log_frame_scalars(frame.index, float(np.degrees(np.linalg.norm(d[:3]))), float(np.linalg.norm(d[3:])),
                                  int(est.num_inliers), float(est.rmse_px))
    return Path(path)


def find_rrd(out_dir: str | os.PathLike) -> Path:
    """OUT_DIR/run.rrd (or the .rrd path itself); InputError naming the fix when it is missing."""
    p = Path(out_dir)
    rrd = p if p.suffix == ".rrd" else p / "run.rrd"
    if not rrd.is_file():
        raise InputError(f"no Rerun recording at {rrd}: run `calib run` without --no-rerun to write one")
    return rrd


def view_run(out_dir: str | os.PathLike) -> subprocess.Popen:
    """Open the run's rrd in the Rerun viewer bundled with rerun-sdk (its own CLI, ``python -m rerun_cli``).

    Returns the viewer process. Raises InputError when there is no rrd, OutputError when there is no display.
    """
    rrd = find_rrd(out_dir)
    if not has_display():
        raise OutputError(f"no display to open the Rerun viewer on: copy {rrd} to a machine with a display "
                          f"and run `rerun {rrd.name}` there")
    return subprocess.Popen([sys.executable, "-m", "rerun_cli", str(rrd)], start_new_session=True)
