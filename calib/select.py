"""Frame selection: which synchronized frames are worth running the network on.

Two passes. Before decoding, ``select_from_stamps`` spreads a budget of frames evenly over the drive's
time span (so a long stop or a burst of messages does not dominate). After decoding, ``frame_quality``
scores each frame: LiDAR points in view under the prior (and in any direction, for runs without a
prior), image texture (gradient energy; a frame of sky or a lens cap gives the network nothing), and a
tiny thumbnail; ``is_near_duplicate`` compares thumbnails so a stationary car does not contribute the
same view many times (which would make the frame spread, and so the covariance, look better than it is).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from calib.errors import InputError
from calib.geometry.camera import project_points
from calib.geometry.point_kernels import row_norms
from calib.types import CameraModel, Frame

MAX_FRAMES = 50  # enough frames for a stable median and bootstrap; the network costs ~1 s a frame on CPU
MIN_POINTS_IN_VIEW = 2000  # CrossI2P samples 20k points; under ~2k in the camera's view matches are too sparse
MIN_POINTS_ANY = 5000  # without a trusted prior we only ask that the scan is not nearly empty
MIN_TEXTURE = 2e-4  # mean squared gradient of [0,1] grey; a uniform/black/overexposed image is ~1e-5
MIN_DEPTH_M = 0.5  # points nearer than this are the vehicle itself or noise
MAX_RANGE_M = 120.0  # beyond the useful range of automotive LiDARs
THUMB_W, THUMB_H = 32, 24  # enough to tell views apart, blind to sensor noise
DUPLICATE_MAD = 0.05  # mean |diff| of unit-std thumbnails: sensor noise ~0.01, 10 Hz frames of a moving car >~0.1


@dataclass
class FrameScore:
    """Quality of one frame. thumbnail: (THUMB_H, THUMB_W) float32, zero-mean unit-std grey.

    points_in_view: LiDAR points that project into the image under the prior. points_valid: points at a
    usable range in any direction. texture: mean squared image gradient ([0, 1] grey per px).
    reason: None when the frame is usable, else a one-line reason for rejecting it.
    """

    points_in_view: int
    points_valid: int
    texture: float
    thumbnail: np.ndarray
    reason: str | None = None

    @property
    def accepted(self) -> bool:
        return self.reason is None


def select_from_stamps(stamps_ns: np.ndarray | list[int], max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Indices (sorted, unique) of at most ``max_frames`` frames spread evenly over the drive's time span.

    stamps_ns: (N,) integer nanoseconds, any order. For each of ``max_frames`` evenly spaced target times
    the nearest not-yet-taken frame is picked, so gaps in the log are skipped rather than over-sampled.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    if max_frames < 1:
        raise InputError(f"--max-frames must be at least 1 (got {max_frames})")
    n = len(stamps)
    if n <= max_frames:
        return np.arange(n)
    order = np.argsort(stamps, kind="stable")
    s = stamps[order].astype(np.float64)
    targets = np.linspace(s[0], s[-1], max_frames)
    taken = np.zeros(n, dtype=bool)
    picks = []
    for t in targets:
        j = int(np.searchsorted(s, t))
        cands = [k for k in (j - 1, j) if 0 <= k < n]
        # nearest untaken; widen the search if both neighbours are already taken
        lo, hi = j - 1, j
        while not any(not taken[k] for k in cands):
            lo, hi = lo - 1, hi + 1
            cands = [k for k in (lo, hi) if 0 <= k < n]
        k = min((k for k in cands if not taken[k]), key=lambda k: abs(s[k] - t))
        taken[k] = True
        picks.append(order[k])
    return np.sort(np.asarray(picks, dtype=np.int64))


def replacements(stamps_ns, primary, skipped, limit: int) -> list[int]:
    """Frames (indices into stamps_ns) to try in place of the ``skipped`` primary ones, at most ``limit``,
    sorted.

    A skipped frame is replaced by the frame a third of the primary frames' median spacing later (earlier
    at the end of the drive), nearest to that time: far enough that a car that stood still or a view that
    was blocked has likely changed, near enough that the replacement stays in the skipped frame's part of
    the drive (within half the spacing; none where no frame lies there). Each frame is taken once.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    primary = np.sort(np.asarray(list(primary), dtype=np.int64))
    if len(primary) < 2 or not len(skipped) or limit < 1:
        return []
    spacing = float(np.median(np.diff(stamps[primary])))
    order = np.argsort(stamps, kind="stable")
    s = stamps[order]
    used = set(primary.tolist())
    out: list[int] = []
    for k in sorted(int(k) for k in skipped):
        t = int(stamps[k])
        target = t + spacing / 3 if t + spacing / 3 <= s[-1] else t - spacing / 3
        j = int(np.searchsorted(s, target))
        near = [int(order[m]) for m in range(max(j - 2, 0), min(j + 2, len(s)))]
        near = [f for f in near if f not in used and 0 < abs(int(stamps[f]) - t) <= spacing / 2]
        if near:
            f = min(near, key=lambda f: abs(int(stamps[f]) - target))
            used.add(f)
            out.append(f)
            if len(out) >= limit:
                break
    return sorted(out)


def _grey01(image_rgb: np.ndarray) -> np.ndarray:
    img = np.asarray(image_rgb)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"image must be (H, W, 3) RGB, got shape {img.shape}")
    return cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0


def texture_energy(grey01: np.ndarray) -> float:
    """Mean squared Sobel gradient of a [0, 1] grey image, measured at ~640 px width (scale-independent)."""
    h, w = grey01.shape
    s = min(1.0, 640.0 / w)
    g = cv2.resize(grey01, (max(int(w * s), 8), max(int(h * s), 8)), interpolation=cv2.INTER_AREA) if s < 1 else grey01
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) / 8.0  # /8: Sobel kernel gain, so a unit ramp gives 1
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    return float(np.mean(gx * gx + gy * gy))


def thumbnail(grey01: np.ndarray) -> np.ndarray:
    """(THUMB_H, THUMB_W) zero-mean unit-std thumbnail: blind to exposure changes, not to the view."""
    t = cv2.resize(grey01, (THUMB_W, THUMB_H), interpolation=cv2.INTER_AREA).astype(np.float32)
    return (t - t.mean()) / max(float(t.std()), 1e-3)


def frame_quality(
    image_rgb: np.ndarray,
    xyz_prior_cam: np.ndarray,
    camera: CameraModel,
    prior_trusted: bool = True,
    min_points_in_view: int = MIN_POINTS_IN_VIEW,
    min_points_any: int = MIN_POINTS_ANY,
    min_texture: float = MIN_TEXTURE,
) -> FrameScore:
    """Score one frame. image_rgb: (H, W, 3) uint8. xyz_prior_cam: (N, 3) cloud in the prior camera frame (m).

    prior_trusted: when False (no prior given) the in-view count is reported but only ``points_valid``
    gates the frame, since the camera may look anywhere.
    """
    xyz = np.asarray(xyz_prior_cam, dtype=np.float64).reshape(-1, 3)
    grey = _grey01(image_rgb)
    rng = row_norms(xyz)
    ok = np.isfinite(rng) & (rng > MIN_DEPTH_M) & (rng < MAX_RANGE_M)
    valid = int(ok.sum())
    front = ok & (xyz[:, 2] > MIN_DEPTH_M)
    in_view = 0
    if front.any():
        uv, _ = project_points(xyz[front], camera)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
        in_view = int(np.count_nonzero(inside))
    tex = texture_energy(grey)
    reason = None
    if valid < min_points_any:
        reason = f"only {valid} LiDAR points at usable range (need {min_points_any})"
    elif prior_trusted and in_view < min_points_in_view:
        reason = f"only {in_view} LiDAR points in the camera's view under the prior (need {min_points_in_view})"
    elif tex < min_texture:
        reason = f"too little image texture ({tex:.2e} < {min_texture:.0e}): dark, blank or overexposed"
    return FrameScore(points_in_view=in_view, points_valid=valid, texture=tex, thumbnail=thumbnail(grey), reason=reason)


def is_near_duplicate(prev_score: FrameScore | None, score: FrameScore, mad: float = DUPLICATE_MAD) -> bool:
    """True when ``score``'s view is nearly the one of ``prev_score`` (the car did not move).

    Compares normalised thumbnails by mean absolute difference; None (no previous frame) is never a duplicate.
    """
    if prev_score is None:
        return False
    return float(np.mean(np.abs(prev_score.thumbnail - score.thumbnail))) < mad


def spread_frames(log, plan, max_frames: int, candidate_factor: float, neighbour_scans: bool, skipped: list[int]):
    """Stage 1's frames, decoded: ``max_frames`` spread evenly over the drive's time span; then, for each
    one the content gates skipped (``skipped``, filled by the caller while the first pass streams), a frame
    in its part of the drive (``replacements``; ``candidate_factor`` x max_frames decoded at most). Each
    pass streams in log order. Taking the first max_frames of candidate_factor x max_frames spread
    candidates (as before) left the end of a drive unused: its last 38 %, when no frame was skipped."""
    from calib.io import iter_frames

    stamps = [p.scan_stamp_ns for p in plan.pairs]
    if not stamps:
        return
    primary = [int(i) for i in select_from_stamps(stamps, max_frames)]
    yield from iter_frames(log, plan=plan, frame_indices=primary, neighbour_scans=neighbour_scans)
    spare = int(np.ceil(max_frames * candidate_factor)) - len(primary)
    more = replacements(stamps, primary, skipped, spare)
    if more:
        yield from iter_frames(log, plan=plan, frame_indices=more, neighbour_scans=neighbour_scans)


def thin_frame(frame: Frame, max_points: int, rng) -> Frame:
    """A copy of the frame with at most max_points points (what refinement and review need)."""
    cloud = frame.cloud
    if len(cloud) > max_points:
        keep = np.sort(rng.choice(len(cloud), max_points, replace=False))
        cloud = replace(cloud, xyz=cloud.xyz[keep], **{name: None if getattr(cloud, name) is None else
                                                       getattr(cloud, name)[keep] for name in ("intensity", "time_s", "ring")})
    return replace(frame, cloud=cloud)


def pick_review_frames(frames: list[Frame], count: int) -> list[Frame]:
    """``count`` frames evenly spread over ``frames`` (all of them where there are no more): the overlays."""
    if len(frames) <= count:
        return list(frames)
    idx = np.linspace(0, len(frames) - 1, count).round().astype(int)
    return [frames[i] for i in idx]
