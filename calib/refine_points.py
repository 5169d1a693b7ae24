"""The frame's points for refinement's objective at a start (calib/refine.py): occlusion culled, subsampled,
each depth-edge point given the image-edge channel it is matched against, and a contour whose place between
two rings is uncertain (its span) read as samples along it.

Pose-dependent (the culling, the channels and the spans' lengths are taken at the start), unlike
calib/refine_scene.py, which holds what every start shares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.geometry.lidar_edges import ACROSS_RINGS, ALONG_RING, INTENSITY_STEP
from calib.refine_kernel import camera_code, project_transformed, visible_inside
from calib.refine_scene import REF_WIDTH, SIDEWAYS, UP_DOWN, SceneFrame
from calib.types import CameraModel

# Defaults, each with why (tuned on synthetic drives only; never on the real validation frames).
MAX_EDGE_POINTS = 1500  # per frame: enough to pin 6 DoF
MAX_NID_POINTS = 1500  # per frame, for the intensity histogram
MARGIN_PX = 10.0  # edge points must project this far inside the image at the start
MIN_DEPTH_M = 0.5  # and be this far in front of the camera
SPAN_MIN_PX = 12.0  # a contour whose span (the step between its two rays) projects longer than this (at KITTI width;
# beyond the fine map's 10 px reach from its midpoint) is read along the span (spread_spans). At 4 px an HDL-64E's 0.4 deg
# steps (6 px) were read so too, and from 1 deg / 5 cm starts seed 3's optimum went 0.07 / 1.2 -> 0.73 deg / 19 cm
SPAN_MAX_PX = 40.0  # ... and no longer than this (a VLP-16's 2 deg step is ~30 px); a longer one (a VLP-32C's outer
# beams, 2.3-9 deg apart) is read at its midpoint: the lowest of many samples over ~100 px is low anywhere in
# texture, and read so the sample log's answer from the 1 deg prior went 0.021 -> 0.226 deg (docs/results.md, s. 17)
SPAN_STEP_PX = 4.0  # samples this far apart along a span (the coarse map's blur is 3 px), at most SPAN_MAX_SAMPLES
SPAN_MAX_SAMPLES = 8  # of them; 2 px / 16 did no better on a VLP-16 drive (from the truth 0.08 deg / 4.0 cm against
# 0.07 / 5.6; from 1 deg / 5 cm starts 0.43-2.1 deg against 0.44-2.1) at 1.7x the time
SPAN_BUDGET = 3.0  # a frame's samples at most this x its contour budget (the wide spans beyond it are thinned)
STEP_SHARE = 0.5  # intensity steps (lidar_edges.intensity_edges) take at most this share of a frame's edge points


@dataclass
class FramePoints:
    """One frame's points at a start (its maps are in the Scene's stack)."""

    camera: CameraModel
    edge_xyz: np.ndarray  # (E, 3) LiDAR frame
    edge_ch: np.ndarray  # (E,) the image-edge channel each is matched against (refine_scene.UP_DOWN, ...)
    edge_gsize: np.ndarray  # (E,) the size of the group of samples each belongs to (spread_spans; 1: alone)
    nid_xyz: np.ndarray  # (P, 3)
    nid_int: np.ndarray  # (P,) in [0, 1]

    @property
    def contours(self) -> int:
        """Depth-edge points (each group of span samples counts once)."""
        return round(float(np.sum(1.0 / np.maximum(self.edge_gsize, 1))))


def visible_mask(frame: SceneFrame, T_init: np.ndarray, want_nid: bool) -> np.ndarray:
    """Occlusion culling at the start pose: the z-buffer of the whole cloud, then the edge points (and, for
    NID, every point) against it: visible_inside's mask (compiled; it releases the GIL)."""
    camera = frame.camera
    return visible_inside(T_init, frame.edge_xyz, frame.xyz, camera.K, *camera_code(camera), camera.width,
                          camera.height, MARGIN_PX * camera.width / REF_WIDTH, MIN_DEPTH_M,
                          want_nid and frame.intensity is not None)


def frame_points(frame: SceneFrame, T_init: np.ndarray, rng: np.random.Generator, want_nid: bool,
                 max_edge: int = MAX_EDGE_POINTS, max_nid: int = MAX_NID_POINTS, seen: np.ndarray | None = None
                 ) -> FramePoints:
    """The frame's points for the objective at T_init: occlusion culled (``seen``: visible_mask's mask, where
    already computed), subsampled, wide spans read along (spread_spans)."""
    edge_xyz, xyz, ne = frame.edge_xyz, frame.xyz, len(frame.edge_xyz)
    seen = visible_mask(frame, T_init, want_nid) if seen is None else seen
    keep = np.flatnonzero(seen[:ne])
    steps = frame.edge_kind[keep] == INTENSITY_STEP
    if steps.any():
        keep = _share_steps(keep[~steps], keep[steps], rng, max_edge)
    elif len(keep) > max_edge:
        keep = rng.choice(keep, max_edge, replace=False)
    nid_xyz, nid_int = np.zeros((0, 3)), np.zeros(0)
    if want_nid and frame.intensity is not None:  # NID's points are drawn from the visible scan
        p_idx = np.flatnonzero(seen[ne:])
        if len(p_idx) > max_nid:
            p_idx = rng.choice(p_idx, max_nid, replace=False)
        if len(p_idx):
            inten = frame.intensity[p_idx].astype(np.float64)  # (float32 from a scan: its percentiles as before)
            lo, hi = np.percentile(inten, [1, 99])
            nid_xyz = xyz[p_idx]
            nid_int = np.clip((inten - lo) / max(hi - lo, 1e-9), 0, 1)
    channels = edge_channels(T_init, edge_xyz[keep], frame.edge_kind[keep], frame.camera)
    spans = None if frame.edge_span is None else frame.edge_span[keep]
    samples, of, gsize = spread_spans(T_init, edge_xyz[keep], spans, frame.camera, SPAN_BUDGET * max_edge)
    return FramePoints(frame.camera, samples, channels[of], gsize, nid_xyz, nid_int)


def _share_steps(contours: np.ndarray, steps: np.ndarray, rng: np.random.Generator, max_edge: int) -> np.ndarray:
    """The edge points kept of a frame's visible depth contours and intensity steps (indices into its edges):
    at most STEP_SHARE x max_edge steps, the contours filling the rest of max_edge; in the frame's order."""
    cap = int(STEP_SHARE * max_edge)
    if len(steps) > cap:
        steps = rng.choice(steps, cap, replace=False)
    room = max_edge - len(steps)
    if len(contours) > room:
        contours = rng.choice(contours, room, replace=False)
    return np.sort(np.r_[contours, steps])


def spread_spans(T: np.ndarray, edge_xyz: np.ndarray, spans: np.ndarray | None, camera: CameraModel,
                 budget: float = np.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(samples (S, 3), the edge each samples (S,), each sample's group size (S,)): a contour whose span
    (lidar_edges.depth_edges: it lies somewhere on edge +- span) projects at T longer than SPAN_MIN_PX and no
    longer than SPAN_MAX_PX is read at points up to SPAN_STEP_PX apart along it, and scores the lowest of them
    (refine_kernel.edge_cost_sums' groups); the others are read at their point alone. Where the samples would
    pass ``budget``, an even stride of the wide contours is kept (every narrow one is).

    Read at its midpoint alone, a contour between two rings 2 deg apart (a VLP-16) is up to 1 deg off: ~15 px
    at KITTI's focal length, beyond the fine map's reach and into the next image edge (a car's windows under
    its roof line). The midpoint is unbiased only on average, and the objective is not an average: on a
    VLP-16 drive started at the truth the optimum lay 0.76 deg / 6.8 cm from it. At the truth every
    contour's span holds its image edge, so the truth scores as well as any pose can."""
    n = len(edge_xyz)
    alone = edge_xyz, np.arange(n), np.ones(n, np.int64)
    if spans is None or n == 0:
        return alone
    K, code = camera.K, camera_code(camera)
    uv0, _ = project_transformed(T, edge_xyz - spans, K, *code)
    uv1, _ = project_transformed(T, edge_xyz + spans, K, *code)
    length = np.nan_to_num(np.linalg.norm(uv1 - uv0, axis=1), nan=0.0) * REF_WIDTH / camera.width
    wide_enough = (length > SPAN_MIN_PX) & (length <= SPAN_MAX_PX)
    k = np.where(wide_enough, np.minimum(np.ceil(length / SPAN_STEP_PX).astype(np.int64) + 1, SPAN_MAX_SAMPLES), 1)
    if np.all(k == 1):
        return alone
    wide = np.flatnonzero(k > 1)
    room = budget - (n - len(wide))  # samples left for the wide ones once each narrow one has its own
    if k[wide].sum() > room:  # an even stride through them (their order is the scan's): the rest are left out
        take = max(int(room // max(k[wide].mean(), 1)), 0)
        drop = np.setdiff1d(wide, wide[np.linspace(0, len(wide) - 1, take).astype(np.int64)] if take else [])
        k[drop] = 0
    of = np.repeat(np.arange(n), k)
    first = np.repeat(np.cumsum(k) - k, k)
    size = k[of]
    t = np.where(size > 1, -1.0 + 2.0 * (np.arange(len(of)) - first) / np.maximum(size - 1, 1), 0.0)
    return edge_xyz[of] + t[:, None] * spans[of], of, size


def edge_channels(T: np.ndarray, edge_xyz: np.ndarray, kind: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Per depth-edge point, the image-edge channel it is matched against: where its contour runs in the
    image at T (up and down, or sideways). The contour of a jump along a ring runs across the rings, in
    elevation; that of a jump between rings runs along them, in azimuth; a step of 0.01 x the range along
    it, projected, gives its image direction. Unknown kinds (-1) and intensity steps (lidar_edges.INTENSITY_STEP)
    are matched against any edge."""
    if not len(edge_xyz):
        return np.zeros(0, np.int64)
    x, y, z = edge_xyz.T
    rho = np.maximum(np.hypot(x, y), 1e-9)
    r = np.maximum(np.linalg.norm(edge_xyz, axis=1), 1e-9)
    along = np.stack([-z * x / (r * rho), -z * y / (r * rho), rho / r], axis=1)  # elevation direction
    sideways = np.stack([-y / rho, x / rho, np.zeros_like(x)], axis=1)  # azimuth direction
    tangent = np.where((kind == ALONG_RING)[:, None], along, sideways)
    K, code = camera.K, camera_code(camera)
    uv0, _ = project_transformed(T, edge_xyz, K, *code)
    uv1, _ = project_transformed(T, edge_xyz + 0.01 * r[:, None] * tangent, K, *code)
    du, dv = np.abs(uv1 - uv0).T
    ch = np.where(dv >= du, UP_DOWN, SIDEWAYS)
    oriented = (kind == ALONG_RING) | (kind == ACROSS_RINGS)  # an intensity step's boundary runs any way
    return np.where(oriented & np.isfinite(du) & np.isfinite(dv), ch, -1).astype(np.int64)


__all__ = ["FramePoints", "edge_channels", "frame_points", "spread_spans", "visible_mask"]
