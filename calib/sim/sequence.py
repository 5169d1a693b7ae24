"""Drives through a synthetic world: frames at 10 Hz along a trajectory, with motion and time offsets.

Timing: a sweep starts facing backwards and lasts ``period_s``; the camera is triggered when the LiDAR
faces forward (half a sweep in, like KITTI) plus ``time_offset_ms``. The scan's ``stamp_ns`` is that
forward-facing instant, so per-point ``time_s`` runs from -period/2 to +period/2 and ``gap_ns`` (image stamp
minus scan stamp) is exactly the time offset: nearest-stamp sync pairs them without ambiguity. A camera whose
stamps lie (``stamp_latency_ms``: a driver that stamps on receipt, an unsynchronised clock) is stamped that much
after its exposure; nothing in the log shows it. A rolling shutter (``readout_ms``: the time from its
first row to its last) exposes each row at its own instant, the middle row at the exposure time; each row is
rendered from the car's pose at its instant (the world's moving actors stay where they are at the exposure
time). Each point is measured from the pose at its own time (motion distortion, switch off with ``motion_distortion=False``);
moving actors are placed at the sweep's middle for the scan and at the exposure time for the image.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from calib.errors import InputError
from calib.sim.ego_body import EGO_BODIES, composite_body, hood_mesh
from calib.sim.imaging import develop, random_imaging
from calib.sim.lidar import get_lidar_model
from calib.sim.render import SimScene, random_lighting, render_lidar, render_radiance
from calib.sim.rig import Rig
from calib.sim.world import make_world
from calib.types import Frame, Image, PointCloud


@dataclass
class Trajectory:
    """Vehicle driving +x along a lane at ``speed`` m/s with a gentle weave (amplitude m, period s); with
    ``speed_swing`` the speed is ``speed + speed_swing * sin(2 pi t / swing_period_s)`` (braking and speeding
    up, as a real drive does: what tells a camera's latency from its mount, calib.latency_check)."""

    x0: float
    y0: float
    speed: float
    weave_m: float = 0.3
    weave_period_s: float = 9.0
    speed_swing: float = 0.0
    swing_period_s: float = 8.0

    def speed_at(self, t: np.ndarray | float) -> np.ndarray:
        """Forward speed (m/s) at time t (s)."""
        t = np.asarray(t, dtype=np.float64)
        return self.speed + self.speed_swing * np.sin(2 * np.pi * t / self.swing_period_s)

    def pose(self, t: np.ndarray | float) -> np.ndarray:
        """T_world_vehicle (4, 4) at time t (s), or (N, 4, 4) for an array of times."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        w = 2 * np.pi / self.weave_period_s
        x = self.x0 + self.speed * t
        speed = self.speed
        if self.speed_swing:
            ws = 2 * np.pi / self.swing_period_s
            x = x + self.speed_swing * (1 - np.cos(ws * t)) / ws
            speed = self.speed_at(t)
        y = self.y0 + self.weave_m * np.sin(w * t)
        yaw = np.arctan2(self.weave_m * w * np.cos(w * t), speed)
        c, s = np.cos(yaw), np.sin(yaw)
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
        T[:, 0, 3], T[:, 1, 3] = x, y
        return T if len(t) > 1 else T[0]


LIDAR_STAMPS = {"forward": 0.5, "end": 1.0}  # where in its sweep a scan is stamped: facing forward (the default,
# KITTI-like), or at its last firing (ROS's Velodyne drivers by default, nuScenes)


def simulate_drive(seed: int, num_frames: int, rig: Rig, time_offset_ms: float = 0.0, speed_mps: float = 8.0,
                   rate_hz: float = 10.0, motion_distortion: bool = True, start_stamp_ns: int = 1_700_000_000_000_000_000,
                   column_scale: float = 1.0, camera_frame_id: str = "camera_optical",
                   lidar_frame_id: str = "lidar", nthreads: int = 0, keep_depth: bool = False,
                   speed_swing_mps: float = 0.0, stamp_latency_ms: float = 0.0, weave_m: float | None = None,
                   weave_period_s: float = 9.0, readout_ms: float = 0.0, lidar_stamp: str = "forward",
                   ego_body: str = "none") -> Iterator[Frame]:
    """Yield ``num_frames`` synchronized Frames of one drive; ``Frame.meta`` holds the world poses.

    Deterministic per seed. ``T_cam_lidar_gt`` is the rig's ground truth on every frame; ``gap_ns`` is the
    image stamp minus the scan stamp (the offset, plus ``stamp_latency_ms``: the camera's stamps that much
    after its exposures). ``speed_swing_mps``: the speed swings that far either side of ``speed_mps``
    (Trajectory). ``weave_m``: the weave's amplitude (default: drawn, 0-0.5 m) over ``weave_period_s``: 1.5 m over
    5 s turns the car at up to 0.3 rad/s. ``readout_ms``: a rolling shutter's readout, top row to bottom row
(0: a global shutter). ``keep_depth`` adds the camera's z-depth image (H, W) f32 (m, inf = sky)
    as ``meta["depth"]``. ``lidar_stamp``: "end" stamps each scan at its sweep's last firing instead of its
    forward-facing instant (the camera's exposure as before: the gaps then half a sweep less). ``ego_body``:
    "hood" draws the ego vehicle's body into the lower part of every image (calib.sim.ego_body), "none" not.
    """
    if num_frames < 1:
        raise InputError(f"num_frames must be >= 1, got {num_frames}")
    if lidar_stamp not in LIDAR_STAMPS:
        raise InputError(f"lidar_stamp must be one of {', '.join(LIDAR_STAMPS)}, got {lidar_stamp!r}")
    if not 0.0 <= readout_ms <= 100.0:
        raise InputError(f"readout_ms must lie in [0, 100] (a camera reads its rows out within a frame), got {readout_ms}")
    if ego_body not in EGO_BODIES:
        raise InputError(f"ego_body must be one of {', '.join(EGO_BODIES)}, got {ego_body!r}")
    body = SimScene(hood_mesh(rig.camera), nthreads) if ego_body == "hood" else None
    rng = np.random.default_rng([int(seed), 0xD21E])
    duration = num_frames / rate_hz
    world = make_world(seed, length_m=max(240.0, speed_mps * duration + 80.0))
    lane = min(world.lanes_y)  # rightmost lane driving +x
    weave = float(rng.uniform(0.0, 0.5)) if speed_mps > 0.5 else 0.0  # a parked car does not weave
    if speed_swing_mps < 0 or speed_swing_mps > speed_mps:
        raise InputError(f"speed_swing_mps must lie in [0, speed_mps] (the car never reverses), got {speed_swing_mps}")
    weave = weave if weave_m is None else float(weave_m)  # (drawn either way: the same random stream after it)
    traj = Trajectory(20.0, lane, speed_mps, weave_m=weave, weave_period_s=weave_period_s, speed_swing=speed_swing_mps)
    ts = np.arange(0.0, duration + 0.2, 0.05)
    world.drop_actors_near(traj.pose(np.r_[ts, ts[-1] + 0.05])[:, :2, 3], np.r_[ts, ts[-1] + 0.05], radius=5.0)
    model = get_lidar_model(rig.lidar_model, column_scale)
    light = random_lighting(rng)
    imaging = random_imaging(rng)
    imaging.motion_blur_px = 0
    T_cl = rig.T_cam_lidar
    for i in range(num_frames):
        t0 = i / rate_hz
        t_cam = t0 + model.period_s / 2 + time_offset_ms * 1e-3
        scene = SimScene(world.mesh_at(t0 + model.period_s / 2), nthreads)
        T_wl = traj.pose(t0 + model.period_s / 2) @ rig.T_vehicle_lidar  # at the stamp (LiDAR facing forward)
        pose_at = (lambda ts, t0=t0: traj.pose(t0 + ts) @ rig.T_vehicle_lidar) if motion_distortion else None
        scan = render_lidar(scene, model, T_wl, rng, pose_at=pose_at, sweep_index=i)
        if abs(time_offset_ms) > 1e-3:
            scene = SimScene(world.mesh_at(t_cam), nthreads)
        T_wc = traj.pose(t_cam) @ rig.T_vehicle_cam
        rows = T_wc
        if readout_ms > 0:  # row r exposed at t_cam + readout * (r / (H - 1) - 1/2)
            H = rig.camera.height
            rows = traj.pose(t_cam + readout_ms * 1e-3 * (np.arange(H) / (H - 1) - 0.5)) @ rig.T_vehicle_cam
        radiance, depth = render_radiance(scene, rig.camera, rows, light)
        if body is not None:
            radiance, depth = composite_body(radiance, depth, body, rig.camera, rows, light)
        pixels = develop(radiance, imaging, rng, meter_mask=np.isfinite(depth))
        extra = {"depth": depth.astype(np.float32)} if keep_depth else {}
        into = LIDAR_STAMPS[lidar_stamp] * model.period_s  # the stamp's time into the sweep
        stamp = start_stamp_ns + int(round((t0 + into) * 1e9))
        cam_stamp = start_stamp_ns + int(round((t_cam + stamp_latency_ms * 1e-3) * 1e9))
        time_s = (scan.time_s - into).astype(np.float32)
        cloud = PointCloud(scan.xyz, scan.intensity, time_s, stamp, lidar_frame_id)
        if lidar_stamp != "forward":
            T_wl = traj.pose(t0 + into) @ rig.T_vehicle_lidar
        yield Frame(i, cloud, Image(pixels, cam_stamp, camera_frame_id), rig.camera, cam_stamp - stamp,
                    T_cam_lidar_gt=T_cl.copy(),
                    meta={"T_world_lidar": T_wl, "T_world_cam": T_wc, "T_world_vehicle": traj.pose(t0 + into),
                          "seed": int(seed), "lidar_model": rig.lidar_model, "ring": scan.ring, **extra})


__all__ = ["Trajectory", "simulate_drive"]
