"""Ego-motion of a spinning LiDAR from two consecutive scans, and deskewing a scan with it.

A spinning LiDAR measures each point from wherever the vehicle was at that point's instant, so a scan taken
at 8 m/s is smeared by ~0.8 m over a 100 ms sweep. The camera sees the world from one instant; the
extrinsic relates the two sensors at the SAME instant. Without deskewing, a few centimetres of that smear
end up in the calibrated translation (tools/bench_motion_distortion.py).

The motion comes from the log itself (no odometry topic is needed): the scan is registered against its
neighbour on the same topic (open3d point-to-plane ICP, coarse to fine), the relative pose over the time
between the two stamps is turned into a constant body twist (angular, linear velocity in the LiDAR frame),
and each point is moved from its own time to a reference time (the camera's exposure). The registration
uses the raw pair: both scans are smeared alike, so their relative pose is nearly unbiased.

Twist convention: the LiDAR pose at time s after the scan stamp is P(s) = P(0) @ se3_exp(s * xi), with
xi = [w (rad/s), v (m/s)] in the LiDAR frame at the stamp (rotation first, as in calib.geometry.se3).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calib._jit import compiled
from calib.geometry.lidar_edges import MIN_RANGE_M as MIN_EDGE_RANGE_M
from calib.geometry.lidar_edges import scan_edges, scan_lines
from calib.geometry.point_kernels import row_norms
from calib.geometry.se3 import se3_log
from calib.types import Frame

VOXEL_M = 0.4  # registration voxel: ~8k points from a 64-beam scan; 0.25 m changed the speed by < 0.05 m/s at +40 ms
MIN_RANGE_M, MAX_RANGE_M = 2.5, 60.0  # nearer is the vehicle itself; farther is sparse and noisy
ICP_STAGES_M = (1.5, 0.6, 0.25)  # max correspondence distance per stage: 1.5 m captures 15 m/s at 10 Hz
TWIST_DECIMALS = 6  # see estimate_ego_motion
MIN_FITNESS = 0.5  # fraction of points with a partner at the last stage; below it the pair did not register
MAX_SPEED_MPS = 70.0  # faster than any road vehicle: a registration this fast is wrong
MAX_RATE_DPS = 120.0
MIN_CONDITION = 0.01  # smallest / largest eigenvalue of the matched normals' scatter: below it translation is unpinned


@dataclass
class EgoMotion:
    """Constant twist over a sweep. ok False: reason says why it could not be estimated (no deskewing)."""

    twist: np.ndarray  # (6,) [w rad/s, v m/s] in the LiDAR frame
    ok: bool
    reason: str = ""
    fitness: float = 0.0

    @property
    def speed_mps(self) -> float:
        return float(np.linalg.norm(self.twist[3:]))

    @property
    def yaw_rate_dps(self) -> float:
        return float(np.rad2deg(np.linalg.norm(self.twist[:3])))


def deskew(xyz: np.ndarray, time_s: np.ndarray, twist: np.ndarray, t_ref_s: float = 0.0) -> np.ndarray:
    """Points measured at their own times -> the LiDAR frame at ``t_ref_s`` (all times relative to the stamp).

    p_ref = exp(-t_ref xi) exp(t xi) p = exp((t - t_ref) xi) p for a constant twist. Over a sweep the
    rotation is small, so the translation part uses the first-order V(w) ~ I + w^/2 (error < 1e-4 m at
    20 deg/s). Returns float64 (N, 3).
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    dt = np.asarray(time_s, dtype=np.float64).reshape(-1) - float(t_ref_s)
    twist = np.asarray(twist, dtype=np.float64).reshape(6)
    # exp(dt w) turns every point about the same axis k, by its own angle dt |w| (Rodrigues, no 3x3 per point)
    speed = float(np.linalg.norm(twist[:3]))
    k = twist[:3] / speed if speed > 0 else np.zeros(3)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])  # k x p = K p
    # rotated = xyz cos + (k x xyz) sin + k (k . xyz)(1 - cos); translation: dt v + (dt w) x (dt v) / 2. The two
    # products go to BLAS as before; the rest is one compiled pass in numpy's order of operations (the same bits)
    return _moved(xyz, xyz @ K.T, xyz @ k, dt, speed, k, twist[3:], np.cross(twist[:3], twist[3:]))


@compiled
def _moved(xyz, k_cross, k_dot, dt, speed, k, v, w_cross_v):  # pragma: no cover (compiled)
    """xyz * c + k_cross * s + outer(k_dot, k) * (1 - c) + dt v + 0.5 dt^2 (w x v), c and s the cos and sin of
    dt * speed, summed as numpy sums the expression written so."""
    out = np.empty_like(xyz)
    for i in range(xyz.shape[0]):
        angle = dt[i] * speed
        c, s = np.cos(angle), np.sin(angle)
        half_dt2 = 0.5 * (dt[i] * dt[i])
        for j in range(3):
            rotated = xyz[i, j] * c + k_cross[i, j] * s + k_dot[i] * k[j] * (1 - c)
            out[i, j] = rotated + dt[i] * v[j] + half_dt2 * w_cross_v[j]
    return out


def _o3d_cloud(xyz: np.ndarray, normals: bool):
    from calib._open3d import open3d

    o3d = open3d()
    r = row_norms(xyz)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz[(r > MIN_RANGE_M) & (r < MAX_RANGE_M)]))
    pc = pc.voxel_down_sample(VOXEL_M)
    if normals:  # point-to-plane needs them on the target only
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * VOXEL_M, max_nn=30))
    return pc


def register(source_xyz: np.ndarray, target_xyz: np.ndarray, T_init: np.ndarray | None = None
             ) -> tuple[np.ndarray, float, float]:
    """Point-to-plane ICP, coarse to fine: T (4, 4) with target ~ T @ source, fitness, condition.

    condition: see _translation_condition (near 0 where a direction is unconstrained: a tunnel, a field).
    """
    from calib._open3d import open3d

    o3d = open3d()
    src, tgt = _o3d_cloud(np.asarray(source_xyz, np.float64), False), _o3d_cloud(np.asarray(target_xyz, np.float64), True)
    if len(src.points) < 100 or len(tgt.points) < 100:
        return np.eye(4), 0.0, 0.0
    T = np.eye(4) if T_init is None else np.asarray(T_init, np.float64)
    reg = o3d.pipelines.registration
    res = None
    for dist in ICP_STAGES_M:
        res = reg.registration_icp(src, tgt, dist, T, reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=dist)),
                                   reg.ICPConvergenceCriteria(max_iteration=30))
        T = np.asarray(res.transformation)
    return T, float(res.fitness), _translation_condition(np.asarray(tgt.normals), np.asarray(res.correspondence_set))


def _translation_condition(target_normals: np.ndarray, correspondences: np.ndarray) -> float:
    """Smallest / largest eigenvalue of sum(n n^T) over the point-to-plane pairs of the last ICP stage: how
    evenly the matched surfaces pin translation (near 0 along a tunnel or over an open field).

    The pairs are ICP's own (its last iteration's, within the finest stage's distance); a k-d tree query at
    the final pose gave the same value to 5 digits at 150x the cost (40 ms a registration, session 13)."""
    if len(correspondences) < 10:
        return 0.0
    n = target_normals[correspondences[:, 1]]
    eig = np.linalg.eigvalsh(n.T @ n)
    return float(eig[0] / eig[-1]) if eig[-1] > 0 else 0.0


def estimate_ego_motion(xyz: np.ndarray, neighbour_xyz: np.ndarray, dt_s: float) -> EgoMotion:
    """Constant twist of the scan ``xyz`` from its neighbour on the same topic, whose stamp is ``dt_s``
    seconds later (negative: earlier). Both are raw (smeared) scans in their own LiDAR frames."""
    zero = np.zeros(6)
    if not np.isfinite(dt_s) or abs(dt_s) < 1e-3 or abs(dt_s) > 0.5:
        return EgoMotion(zero, False, f"the neighbouring scan is {dt_s * 1e3:.0f} ms away (needs 1-500 ms)")
    # both scans are smeared alike, so registering them raw already gives the motion between their stamps
    # (a second pass on the deskewed pair changed the speed by < 0.01 m/s on synthetic drives, at 2x the time)
    T, fitness, condition = register(neighbour_xyz, xyz)
    # open3d's ICP is not bit-reproducible (its reductions run in a varying order: ~1e-15 apart between
    # runs), and the refinement downstream can amplify that into a different answer. Rounded to 1e-6
    # (rad/s, m/s: under 1e-7 m over a sweep), the same scans give the same twist, so a log its answer.
    twist = np.round(se3_log(T) / dt_s, TWIST_DECIMALS)
    if fitness < MIN_FITNESS:
        return EgoMotion(zero, False, f"consecutive scans did not register (overlap {fitness:.0%})", fitness)
    if condition < MIN_CONDITION:
        return EgoMotion(zero, False, "consecutive scans leave the motion unconstrained (tunnel or open field)",
                         fitness)
    motion = EgoMotion(twist, True, "", fitness)
    if motion.speed_mps > MAX_SPEED_MPS or motion.yaw_rate_dps > MAX_RATE_DPS:
        return EgoMotion(zero, False, f"scan registration gave an implausible motion ({motion.speed_mps:.0f} m/s, "
                                      f"{motion.yaw_rate_dps:.0f} deg/s)", fitness)
    return motion


def deskew_frame(frame: Frame, intensity_steps: bool = False, latency_s: float = 0.0,
                 T_view: np.ndarray | None = None) -> tuple[Frame, EgoMotion | None, str]:
    """The frame with its scan moved to the camera's exposure time, its motion, and why not ("" when done).

    Uses (and drops) ``frame.meta["neighbour_cloud"]`` (calib.io.iter_frames ``neighbour_scans=True``).
    The reference time is the image stamp (``gap_ns`` after the scan stamp): the extrinsic relates the two
    sensors at one instant. A scan without a neighbour (or whose motion cannot be measured) is returned as it is.
    The scan's depth edges (calib.geometry.lidar_edges) are found on the RAW scan, where neighbouring
    cells of the range image are neighbouring firings (deskewed, near points move across the azimuth
    cells of far ones by parallax and fake or hide range jumps), then deskewed with the time of their
    foreground point: ``meta["depth_edges"]`` (E, 3), their kinds ``meta["depth_edge_kinds"]`` (E,) and
    half-spans ``meta["depth_edge_spans"]`` (E, 3), which calib.refine_scene.prepare_frames takes. With
    ``intensity_steps`` and an intensity field, the scan's intensity steps come after them (lidar_edges.scan_edges).

    A scan without per-point times (KITTI's .bin, nuScenes', older Velodyne drivers), where its storage order
    follows its sweep, has each point's time from its azimuth (calib.geometry.spin_timing), the scan's stamp
    placed in the sweep by where the images fall in it: a camera triggered by the LiDAR's pass (as KITTI's and
    nuScenes' are) is exposed as the LiDAR faces its view centre (under ``T_view``, the run's start) at its stamp
    as logged, ``latency_s`` after the exposure; with a free-running camera the scans are taken as stamped at
    their last firing. Otherwise the scan is taken as measured all at once, at the image's stamp as logged, and
    moved by its motion to the exposure, the smear across the view left in. ``meta["point_times"]``: "field",
    "sweep" or "none"; ``meta["sweep"]``: (SweepTiming, T_view, whether the stamp's phase follows the camera's
    view, that phase) where from the sweep; ``meta["view_smear_m"]``: how far the car moved while the LiDAR swept
    the view, where neither.
    """
    neighbour = frame.meta.pop("neighbour_cloud", None)
    cloud = frame.cloud
    if neighbour is None:
        return frame, None, "no neighbouring scan on the LiDAR topic"
    dt_s = (neighbour.stamp_ns - cloud.stamp_ns) * 1e-9
    motion = estimate_ego_motion(cloud.xyz, neighbour.xyz, dt_s)
    if not motion.ok:
        return frame, motion, motion.reason
    t_ref = frame.gap_ns * 1e-9
    # scan lines from the raw scan: deskewing moves points across the azimuth seam the storage order shows
    ring = cloud.ring if cloud.ring is not None else scan_lines(cloud.xyz).astype(np.int16)
    extra = {"point_times": "field"}
    point_times = cloud.time_s
    if point_times is None:
        period_ns = frame.meta.get("lidar_period_ns")  # the topic's median spacing: a dropped scan doubles dt_s
        point_times, extra = _times_from_sweep(frame, period_ns * 1e-9 if period_ns else abs(dt_s), float(latency_s),
                                               T_view, motion)
    xyz = deskew(cloud.xyz, point_times, motion.twist, t_ref).astype(np.float32)
    raw = np.asarray(cloud.xyz, np.float64)
    near = row_norms(raw) > MIN_EDGE_RANGE_M  # as calib.refine_scene.prepare_frames
    inten = None if cloud.intensity is None else cloud.intensity[near]
    edges, idx, kinds, spans = scan_edges(raw[near], ring[near], inten, intensity_steps)
    times = point_times[near][idx]
    moved = deskew(edges, times, motion.twist, t_ref)
    spans = deskew(edges + spans, times, motion.twist, t_ref) - moved  # each span's end moves with its point
    out = replace(cloud, xyz=xyz, time_s=None if cloud.time_s is None else np.full(len(xyz), t_ref, np.float32),
                  ring=ring)
    meta = {**frame.meta, "deskewed_to_s": t_ref, "depth_edges": moved, "depth_edge_kinds": kinds,
            "depth_edge_spans": spans, **extra}
    return replace(frame, cloud=out, meta=meta), motion, ""


def _times_from_sweep(frame: Frame, sweep_s: float, latency_s: float, T_view: np.ndarray | None, motion: EgoMotion
                      ) -> tuple[np.ndarray, dict]:
    """A scan without per-point times: (its points' times relative to its stamp, deskew_frame's meta on them).
    Only a published ring field tells where one ring ends and the next begins (scan_lines' are guesses). Where
    its images fall in the sweep comes from calib.io.iter_frames (``meta["gap_phase_ns"]``, ``["gap_coherence"]``;
    the frame's own gap, triggered, where absent), as logged: ``latency_s`` after the exposures."""
    from calib.geometry.camera import horizontal_view_deg
    from calib.geometry.spin_timing import point_times_s, stamp_phase, sweep_timing

    view_deg = horizontal_view_deg(frame.camera)
    timing, phase, why = sweep_timing(frame.cloud.xyz, frame.cloud.ring, sweep_s)
    if timing is not None:
        gap_s = frame.meta.get("gap_phase_ns", frame.gap_ns) * 1e-9 + latency_s
        stamp, follows_view, why = stamp_phase(timing, T_view, gap_s, frame.meta.get("gap_coherence", 1.0))
    if why:  # all at the instant the LiDAR faced the camera: the image's stamp as logged
        return np.full(len(frame.cloud), frame.gap_ns * 1e-9 + latency_s), {
            "point_times": "none", "why_no_times": why, "view_smear_m": motion.speed_mps * sweep_s * view_deg / 360.0}
    return point_times_s(timing, phase, stamp), {"point_times": "sweep",
                                                  "sweep": (timing, T_view, follows_view, stamp)}


def deskew_notes(frames: list[Frame], speeds: list[float]) -> list[str]:
    """The run's notes on stage 1b over its ``frames`` (deskew_frame's meta) and the measured ``speeds``."""
    if not speeds:
        return []
    kinds = [f.meta.get("point_times") for f in frames]
    speed = f"median speed {np.median(speeds):.1f} m/s"
    notes = []
    if "field" in kinds:
        notes.append(f"{kinds.count('field')} of {len(frames)} scans deskewed to their image's time with scan-to-scan "
                     f"ego-motion ({speed})")
    if "sweep" in kinds:
        timing, _, follows_view, stamp = next(f.meta["sweep"] for f in frames if f.meta.get("point_times") == "sweep")
        how = (f"the images all at one point of the sweep (a camera triggered by the LiDAR's pass, exposed as it "
               f"faced the camera's view centre): the scans stamped {stamp:.0%} into their sweep" if follows_view else
               "the images anywhere in the sweep (a free-running camera): the scans taken as stamped at their last "
               "firing")
        notes.append(f"{kinds.count('sweep')} of {len(frames)} scans have no per-point times: each point's time taken "
                     f"from its azimuth in the sweep (stored in firing order, turning {timing.describe()}), "
                     f"{how}; deskewed with scan-to-scan ego-motion ({speed})")
    if "none" in kinds:
        left = [f for f in frames if f.meta.get("point_times") == "none"]
        whys = [f.meta["why_no_times"] for f in left]
        notes.append(f"{len(left)} of {len(frames)} scans have no per-point times and none could be taken from the sweep "
                     f"({max(set(whys), key=whys.count)}): each taken as measured all at its image's stamp (where a "
                     f"camera triggered by the LiDAR's pass sees it), its motion measured ({speed}) but not deskewed: "
                     "the car "
                     f"moved {100 * np.median([f.meta['view_smear_m'] for f in left]):.0f} cm while the LiDAR swept the "
                     "camera's view, its edges up to half that off (a driver that publishes per-point times removes it)")
    return notes


__all__ = ["deskew_frame", "deskew_notes", "EgoMotion", "deskew", "estimate_ego_motion", "register"]
