"""Each point's time in a spinning LiDAR's sweep, for clouds published without per-point times.

A spinning LiDAR publishes its returns in firing order (Velodyne's packets, nuScenes' HDL-32E, the simulator):
along each ring the azimuth turns one way, from the sweep's seam (where one scan ends and the next begins)
round to it again. The fraction of the sweep a point is into (its phase) is its azimuth from the seam in the
direction of the turn; times the sweep's period (the scans' spacing) it is the point's time, up to a constant.
The constant is where in its sweep the scan is stamped (``stamp_phase``), from where the images fall in the
sweep: a camera triggered by the LiDAR's pass (KITTI's, nuScenes': every image at one point of the sweep) is
exposed as the LiDAR faces its view centre, at its stamp as logged, which places the scans' stamp; with a
free-running camera the scans are taken as stamped at their last firing. The view centre comes from a reference
extrinsic: the run's start at stage 1b (its prior, or the start sweep's pick); stage 4 moves each scan on where
the answer looks elsewhere (``anchor_move_s``: a shift of the whole scan's times, the scan moved by its twist over
it; calib/sweep_anchor.py).

Where the order does not follow a sweep (a cloud sorted or filtered, a solid-state LiDAR's pattern), no times are
inferred: the scan is used as it is, and the run says why.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.geometry.se3 import optical_axis_yaw

MIN_STEP_DEG, MAX_STEP_DEG = 0.01, 5.0  # a ring's azimuth steps that count: beyond jitter, short of a gap's jump
MIN_TURNING = 0.9  # the share of its steps along the sweep that must turn one way (the simulator's 1.0)
MIN_RETURNS = 1000  # fewer cannot tell an order from chance
ONE_TURN = (0.9, 1.1)  # turns of the azimuth over the whole cloud in storage order that make it firing order
CHUNKS = 360  # firing order is followed over this many runs of returns (jitter between lasers averages out)
MIN_RANGE_M = 1.0  # nearer returns are the vehicle itself
SEAM_SHARE = 1000  # the seam: where each group's first thousandth of returns face (a firing or two of a 64-beam one)
END_SHARE = 0.1  # a group's first and last tenth in firing order: where returns past the seam sit
MIN_COHERENCE = 0.9  # the images' gap_coherence from which the camera is taken as triggered by the LiDAR's pass
# (images within ~7 % of a sweep either side of one point of it; a free-running camera's spread over all of it)
STAMP_WINDOW = (0.1, 1.1)  # a stamp's phase is taken in it: drivers stamp a scan at (or just after) its last
# firing more often than within its first tenth (ROS's velodyne and rslidar drivers by default; nuScenes' 0.97)
FREE_RUNNING_STAMP = 1.0  # where the camera is not triggered, the scans are taken as stamped at their last firing
ASTRAY_PHASE = 0.25  # a return whose phase lies this far from its place in the order is astray
MAX_ASTRAY = 0.05  # more returns astray, and the order is not a steady sweep (gaps in the returns move places a little)


@dataclass(frozen=True)
class SweepTiming:
    """How one scan was swept: where it began, which way it turned, how long it took."""

    seam_deg: float  # azimuth of the sweep's start (LiDAR frame: atan2(y, x))
    direction: int  # +1: counter-clockwise seen from above (azimuth growing), -1: clockwise
    sweep_s: float  # one turn (the spacing of consecutive scans)

    def describe(self) -> str:
        return f"{'counter-clockwise' if self.direction > 0 else 'clockwise'} from {self.seam_deg:.0f} deg"

    def phase(self, azimuth_deg) -> np.ndarray:
        """Fraction of the sweep (0..1) at which the LiDAR faced ``azimuth_deg``."""
        return np.mod(self.direction * (np.asarray(azimuth_deg, np.float64) - self.seam_deg), 360.0) / 360.0


def azimuth_deg(xyz: np.ndarray) -> np.ndarray:
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    return np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0]))


def view_azimuth_deg(T_cam_lidar: np.ndarray) -> float:
    """Azimuth (deg, LiDAR frame) of the camera's optical axis."""
    return float(np.degrees(optical_axis_yaw(T_cam_lidar)))


def sweep_timing(xyz: np.ndarray, ring: np.ndarray | None, sweep_s: float
                 ) -> tuple[SweepTiming | None, np.ndarray | None, str]:
    """(the scan's SweepTiming, each point's phase (N,), "") from its storage order, or (None, None, why not).

    ``ring``: the cloud's published ring (laser) field, or None. Two orders follow a sweep: firing order over the
    whole cloud (every laser of one firing, then the next: Velodyne's packets, nuScenes', the simulator's), told by
    its azimuth turning once round from the first return to the last, steadily (CHUNKS in turn, each its own
    share of the returns); and ring by ring, each ring in firing order (an organised cloud), which needs the ring
    field to tell where one ring ends and the next begins (KITTI's .bin has none: its rings' joins hide in the
    sweep). Phases are the azimuth's from the seam, except near the seam, where returns in the last tenth of
    their ring's (or cloud's) firing order count as late (phase + 1 where under a half), those in its first as early."""
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    az = azimuth_deg(xyz)
    idx = np.flatnonzero(np.linalg.norm(xyz, axis=1) > MIN_RANGE_M)
    if len(idx) < MIN_RETURNS:
        return None, None, f"too few returns ({len(idx)}) to follow its sweep"
    turns = float(np.sum(_wrapped(np.diff(az[idx])))) / 360.0
    if ONE_TURN[0] <= abs(turns) <= ONE_TURN[1]:  # firing order: one group, the whole cloud
        order, group = idx, np.zeros(len(idx), np.int64)
        progress = np.cumsum(np.r_[0.0, _wrapped(np.diff(az[idx]))])
        chunk = np.array([c.mean() for c in np.array_split(progress, CHUNKS)])
        share = float(np.mean(np.sign(np.diff(chunk)) == np.sign(turns)))
    elif ring is not None:
        ring = np.asarray(ring).reshape(-1)
        idx = idx[ring[idx] >= 0]
        order = idx[np.argsort(ring[idx], kind="stable")]  # ring by ring, each in storage order
        group = ring[order]
        step = _wrapped(np.diff(az[order]))
        counted = (group[1:] == group[:-1]) & (np.abs(step) > MIN_STEP_DEG) & (np.abs(step) < MAX_STEP_DEG)
        turns = float(np.sum(step[counted])) / 360.0
        share = float(np.mean(np.sign(step[counted]) == np.sign(turns))) if counted.any() else 0.0
    elif abs(turns) > ONE_TURN[1]:
        return None, None, (f"its points are stored ring by ring (the azimuth turns {abs(turns):.0f} times over the "
                            "cloud) and it has no ring field to tell where each ring begins")
    else:
        return None, None, (f"its azimuth turns {abs(turns):.2f} times over the cloud in storage order, not once round "
                            "as a sweep's firing order does (a cropped or re-sorted cloud), and it has no ring field")
    if share < MIN_TURNING:
        return None, None, (f"its points are not stored in firing order (only {share:.0%} of its steps along the "
                            f"sweep turn one way, {MIN_TURNING:.0%} needed)")
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    counts = np.diff(np.r_[starts, len(order)])
    first = np.concatenate([order[a:a + max(1, n // SEAM_SHARE)] for a, n in zip(starts, counts)])  # each's start
    seam = float(np.degrees(np.angle(np.mean(np.exp(1j * np.radians(az[first]))))))
    timing = SweepTiming(seam, 1 if turns > 0 else -1, float(sweep_s))
    phase = timing.phase(az)
    rank = np.full(len(xyz), 0.5)  # a return's place in its group's firing order (0..1) settles the seam's ambiguity
    rank[order] = (np.arange(len(order)) - np.repeat(starts, counts)) / np.maximum(np.repeat(counts, counts) - 1, 1)
    phase = np.where((rank > 1 - END_SHARE) & (phase < 0.5), phase + 1.0, phase)
    phase = np.where((rank < END_SHARE) & (phase > 0.5), phase - 1.0, phase)
    astray = float(np.mean(np.abs(phase[order] - rank[order]) > ASTRAY_PHASE))
    if astray > MAX_ASTRAY:
        return None, None, (f"its returns do not sweep steadily from where its scan begins ({astray:.0%} of them more "
                            f"than {ASTRAY_PHASE:.0%} of a sweep from where their place in its order puts them)")
    return timing, phase, ""


def _wrapped(deg: np.ndarray) -> np.ndarray:
    return (deg + 180.0) % 360.0 - 180.0


def stamp_phase(timing: SweepTiming, T_view: np.ndarray | None, gap_phase_s: float, coherence: float
                ) -> tuple[float | None, bool, str]:
    """(where in its sweep a scan is stamped, 0..1 of a turn; whether that follows the camera's view; "") or
    (None, False, why not), from where the images fall in the sweep.

    A camera triggered by the LiDAR's pass (``coherence``, gap_phase's, at least MIN_COHERENCE: every image at one
    point of the sweep, ``gap_phase_s`` from the scans' stamps as logged) is exposed as the LiDAR faces its view
    centre (under ``T_view``), which puts the stamp ``gap_phase_s`` after that (modulo a turn, taken within
    STAMP_WINDOW). The seam may lie in the camera's view: the points either side of it are then a sweep apart in
    time, as they were measured. A free-running camera's images fall anywhere in the sweep, and the scans are
    taken as stamped at their last firing (FREE_RUNNING_STAMP)."""
    if coherence < MIN_COHERENCE:
        return FREE_RUNNING_STAMP, False, ""
    if T_view is None:
        return None, False, "no extrinsic to find the camera's view under"
    s = float(timing.phase(view_azimuth_deg(T_view))) - gap_phase_s / timing.sweep_s
    return (s - STAMP_WINDOW[0]) % 1.0 + STAMP_WINDOW[0], True, ""


def point_times_s(timing: SweepTiming, phase: np.ndarray, stamp: float) -> np.ndarray:
    """(N,) each point's time (s, relative to the scan's stamp), the scan stamped at phase ``stamp`` of its sweep."""
    return (np.asarray(phase, np.float64) - float(stamp)) * timing.sweep_s


def anchor_move_s(timing: SweepTiming, T_from: np.ndarray, T_to: np.ndarray) -> float:
    """How much earlier (s) every point's time becomes when the view centre a triggered camera's stamp phase was
    taken under (stamp_phase) is ``T_to``'s instead of ``T_from``'s (the scan then moves by its twist over minus
    this: ``deskew(xyz, -dt, twist, 0)``)."""
    d = float(timing.phase(view_azimuth_deg(T_to)) - timing.phase(view_azimuth_deg(T_from)))
    return ((d + 0.5) % 1.0 - 0.5) * timing.sweep_s  # the nearer way round: a view moved across the seam moves a
    # little, not a sweep (the stamp's phase then just outside STAMP_WINDOW, as stage 1b's choice of turn holds)


__all__ = ["SweepTiming", "anchor_move_s", "azimuth_deg", "point_times_s", "stamp_phase",
           "sweep_timing", "view_azimuth_deg"]
