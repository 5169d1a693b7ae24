"""The pose-independent side of refinement (calib/refine.py): each frame's image edge cost maps and
LiDAR depth edges, computed once per run and shared by every start and score.

Image side: Canny edges with thresholds from the image's own gradient distribution, split by orientation
into two channels (edges that run up and down, edges that run sideways, overlapping between), each one's
distance transform truncated and blurred at two scales (capture, then accuracy), each taken relative to
its local mean (TEXTURE_WINDOW: texture is neutral ground, see edge_cost_maps). LiDAR side: the occluding
contours of calib/geometry/lidar_edges.py (or the deskewed ones a frame brings with it) with their kinds,
from which refine knows which channel each contour point is matched against.

Why two channels: with one, a LiDAR contour is pulled by any image edge nearby, and texture (windows,
markings, a facade's courses) is dense in some parts of an image and not others, so the objective had
optima beside the truth: on the sample log's street its optimum lay 1.0 deg / 25 cm off (a lower score
than the truth's), and from the network's rotation it ran to its bounds on a 50-frame drive of that street.
Matched by orientation (a pole's side against up-and-down edges, a roof line against sideways ones), from
the truth it moved 0.14 deg there instead of 0.41, and from the network's rotation it reached 0.09 deg /
1.4 cm where it had stopped 1.1 deg off (docs/results.md, session 7).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from calib._jit import compiled
from calib.errors import InputError
from calib.geometry.lidar_edges import MIN_RANGE_M, scan_edges
from calib.geometry.point_kernels import row_norms
from calib.types import CameraModel

# Defaults, each with why (tuned on synthetic drives only; never on the real validation frames).
REF_WIDTH = 1242.0  # pixel constants below are for a KITTI-width image and scale with the image width
EDGE_BLUR_PX = 1.0  # Gaussian blur before the image gradient (at KITTI width)
CANNY_PERCENTILE = 80.0  # Canny's high threshold: this percentile of the image's gradient magnitude
SCALES = ((30.0, 3.0), (10.0, 1.0))  # (truncation px, blur sigma px): capture ~3 deg, then sharpen
ORIENTATION_SLACK_DEG = 60.0  # an edge pixel is "up and down" when its gradient lies within this of the
# image's x axis, "sideways" when within this of y: edges at 30-60 deg count as both (45 deg splits and
# 60 deg gave the same answers on the sample log's street, 60 a little better on another)
UP_DOWN, SIDEWAYS = 0, 1  # the channels of edge_cost_maps (and refine's per-point channel; -1: any edge)
CHANNELS = 2
MAP_LEVELS = 65535  # maps are stored as uint16 (value x MAP_LEVELS): two channels in the memory one float32 took
TEXTURE_WINDOW = 1.0  # each map is taken relative to its own local mean over a box this many truncation lengths
# either side (0: off), so texture is neutral ground and only an edge that stands out from its surroundings pulls
# (see edge_cost_maps)


def edge_cost_maps(image_rgb: np.ndarray, scales: tuple = SCALES) -> list[np.ndarray]:
    """One (CHANNELS, H, W) uint16 map per scale, value / MAP_LEVELS in [0, 1]: the truncated, blurred
    distance to the nearest Canny edge of each orientation (UP_DOWN, SIDEWAYS; the lower of the two is
    about the distance to any edge).

    Canny's hysteresis thresholds come from the image's own gradient distribution (80th percentile and
    0.4 of it), so dim and bright frames give comparable edge densities.

    Relative to the local mean (TEXTURE_WINDOW): a map value is 0.5 + (distance cost - its mean over the
    surrounding box), clipped to [0, 1]. Plain ground and dense texture alike read 0.5 (neutral), an edge
    that stands out reads ~0 and the ring around it a little above 0.5; the out-of-image value 1 stays the
    worst. The raw distance is low everywhere in texture (foliage, asphalt, brick: every pixel lies within a
    few px of some Canny edge), so a band of LiDAR contours gained by sliding into it whatever it held: on
    a street where the LiDAR saw only a band about the horizon (an HDL-64E's +2 deg top beam), the
    objective ran from the truth 3 deg down into the textured road. Relative to the local mean it stayed
    within 0.04 deg of the truth there, and within 0.1 deg on every other synthetic drive (docs/results.md,
    session 8).
    """
    img = np.asarray(image_rgb)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"refinement needs (H, W, 3) RGB images, got shape {img.shape}")
    s = img.shape[1] / REF_WIDTH
    grey = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_RGB2GRAY)
    grey = cv2.GaussianBlur(grey, (0, 0), max(EDGE_BLUR_PX * s, 0.5))
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1)
    hi = _percentile_of_magnitude(gx, gy, CANNY_PERCENTILE) + 1e-3
    edges = cv2.Canny(np.ascontiguousarray(gx).astype(np.int16), np.ascontiguousarray(gy).astype(np.int16),
                      0.4 * hi, hi, L2gradient=True)
    tan = np.tan(np.radians(90.0 - ORIENTATION_SLACK_DEG))  # a numpy float64: the comparisons are in float64
    dists = [cv2.distanceTransform(c, cv2.DIST_L2, 5) for c in _not_oriented_edges(edges, gx, gy, float(tan))]
    maps = []
    for trunc, sigma in scales:
        t = trunc * s
        per = []
        for dist in dists:
            m = _truncated(dist, np.float32(t))
            m = cv2.GaussianBlur(m, (0, 0), max(sigma * s, 0.3)) if sigma > 0 else m
            box = None
            if TEXTURE_WINDOW > 0:
                k = 2 * int(round(TEXTURE_WINDOW * t)) + 1
                box = cv2.boxFilter(m, -1, (k, k), borderType=cv2.BORDER_REFLECT)
            per.append(_quantised(m, m if box is None else box, box is not None))
        maps.append(np.stack(per))
    return maps


# The per-pixel steps of edge_cost_maps between OpenCV's, compiled: each gives the numpy expression's bits
# (named in its docstring or comment; tests/test_refine_scene.py holds them to it), in one pass instead of several.
@compiled
def _magnitude_bits(gx, gy):  # pragma: no cover (compiled)
    out = np.empty(gx.size, np.float32)
    fx, fy = gx.ravel(), gy.ravel()
    for i in range(fx.shape[0]):  # np.hypot(gx, gy) in float32
        out[i] = np.hypot(fx[i], fy[i])
    return out.view(np.uint32)  # the bits of non-negative floats order as their values do


@compiled
def _kth_smallest(bits, k):  # pragma: no cover (compiled)
    """The k-th smallest (from 0) of unsigned integers: counts of the top 16 bits, then the low 16 of its bin."""
    counts = np.zeros(65536, np.int64)
    for v in bits:
        counts[v >> 16] += 1
    top, seen = 0, 0
    while seen + counts[top] <= k:
        seen += counts[top]
        top += 1
    counts[:] = 0
    for v in bits:
        if (v >> 16) == top:
            counts[v & 0xFFFF] += 1
    low = 0
    while seen + counts[low] <= k:
        seen += counts[low]
        low += 1
    return np.uint32((top << 16) | low)


def _percentile_of_magnitude(gx: np.ndarray, gy: np.ndarray, q: float) -> float:
    """``float(np.percentile(np.hypot(gx, gy), q))`` of float32 gradients, without sorting: the two order
    statistics np.percentile interpolates between, by counting, then numpy's own interpolation between
    them (np.quantile of the pair at the same weight takes the same steps)."""
    bits = _magnitude_bits(np.ascontiguousarray(gx, np.float32), np.ascontiguousarray(gy, np.float32))
    n = bits.shape[0]
    virtual = (n - 1) * np.true_divide(q, 100)  # as numpy's "linear" method
    below = int(np.floor(virtual))
    pair = np.array([_kth_smallest(bits, below), _kth_smallest(bits, min(below + 1, n - 1))], np.uint32)
    return float(np.quantile(pair.view(np.float32), float(virtual - below)))  # (a Python float: float32 steps)


@compiled
def _not_oriented_edges(edges, gx, gy, tan):  # pragma: no cover (compiled)
    """(~c).astype(np.uint8) of both channels c: edges > 0 & |gx| >= tan |gy| (UP_DOWN), and with gx and gy
    swapped (SIDEWAYS), compared in float64 as numpy does with a float64 ``tan``."""
    up_down = np.empty(edges.shape, np.uint8)
    sideways = np.empty(edges.shape, np.uint8)
    for i in range(edges.shape[0]):
        for j in range(edges.shape[1]):
            ax, ay = abs(np.float64(gx[i, j])), abs(np.float64(gy[i, j]))
            e = edges[i, j] > 0
            up_down[i, j] = 0 if e and ax >= tan * ay else 1
            sideways[i, j] = 0 if e and ay >= tan * ax else 1
    return up_down, sideways


@compiled
def _truncated(dist, t):  # pragma: no cover (compiled)
    """np.minimum(dist, t) / t in float32 (``t`` a float32)."""
    out = np.empty_like(dist)
    for i in range(dist.shape[0]):
        for j in range(dist.shape[1]):
            out[i, j] = min(dist[i, j], t) / t
    return out


@compiled
def _quantised(m, box, relative):  # pragma: no cover (compiled)
    """np.round(np.clip(0.5 + m - box, 0, 1) * MAP_LEVELS).astype(np.uint16) in float32 (without ``relative``:
    of m itself)."""
    out = np.empty(m.shape, np.uint16)
    half, levels = np.float32(0.5), np.float32(MAP_LEVELS)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            v = half + m[i, j] - box[i, j] if relative else m[i, j]
            v = min(max(v, np.float32(0.0)), np.float32(1.0))
            out[i, j] = np.uint16(np.rint(v * levels))
    return out


@dataclass
class SceneFrame:
    """The pose-independent part of one frame (depth edges, edge cost maps, grey): computed once by
    prepare_frames and shared by every start refine_extrinsic and edge_score are given."""

    camera: CameraModel
    cost_maps: list[np.ndarray]  # per scale, (CHANNELS, H, W) uint16 (edge_cost_maps)
    grey: np.ndarray  # (H, W) uint8 (NID reads level / 255)
    xyz: np.ndarray  # (P, 3) finite points beyond 1 m, LiDAR frame (float32 or float64, as given)
    intensity: np.ndarray | None  # (P,) of those points (float32 or float64, as given)
    edge_xyz: np.ndarray  # (E, 3) every depth-edge point, before occlusion culling
    edge_kind: np.ndarray  # (E,) lidar_edges.ALONG_RING / ACROSS_RINGS, or -1 (unknown: any edge)
    edge_span: np.ndarray | None = None  # (E, 3) half-span of each (the contour lies on edge_xyz +- it), or None
    twist: np.ndarray | None = None  # (6,) the LiDAR's body twist [w rad/s, v m/s] at its scan (ego_motion), or None
    sweep: tuple | None = None  # (spin_timing.SweepTiming, T_view, follows_view, stamp phase) where its points'
    # times came from its sweep, the stamp placed by the camera's view under T_view (ego_motion.deskew_frame)

    def moved(self, move) -> SceneFrame:
        """This frame with its points, depth edges and the ends of their spans each put through ``move`` ((N, 3)
        LiDAR points -> the same moved: a rolling shutter's rows, a sweep's anchor); the maps shared, not copied."""
        edges = move(self.edge_xyz)
        spans = None if self.edge_span is None else move(self.edge_xyz + self.edge_span) - edges
        return replace(self, xyz=move(self.xyz).astype(self.xyz.dtype, copy=False), edge_xyz=edges, edge_span=spans)


def camera_key(camera: CameraModel) -> tuple:
    """Frames with equal keys share one camera model: one stack of maps, one projection (refine._groups)."""
    return camera.K.tobytes(), camera.D.tobytes(), camera.width, camera.height, camera.distortion_model


class Scene(list):
    """prepare_frames' answer: its SceneFrames, plus their maps stacked per camera model (built on first
    use, then shared by every start and score: 50 KITTI-size frames stack ~210 MB).

    capacity > 0: each appended frame's maps are copied into its camera's stack as it comes, and the
    frame's own arrays are freed (the pipeline appends frames as its workers return them). The run never
    holds two copies (with the grey as uint8 too, main RSS with 50 frames went 1.43 -> 1.10 GB), and the
    stack of all of a camera's frames is there when refinement starts; stacked at once there it had taken
    0.63 s on one core. Unused capacity is never written, so it takes no memory."""

    def __init__(self, frames=(), capacity: int = 0):
        super().__init__()
        self._stacks: dict[tuple[int, ...], tuple[list[np.ndarray], np.ndarray]] = {}
        self._capacity = int(capacity)
        self._growing: dict[tuple, tuple[list[int], list[np.ndarray], np.ndarray]] = {}  # camera key -> ids, stacks
        for frame in frames:
            self.append(frame)

    def append(self, frame: SceneFrame) -> None:
        super().append(frame)
        if self._capacity > 0:
            self._grow(len(self) - 1, frame)

    def _grow(self, i: int, f: SceneFrame) -> None:
        key = camera_key(f.camera)
        h, w = f.grey.shape
        if key not in self._growing:
            self._growing[key] = ([], [np.empty(self._capacity * CHANNELS * h * w, m.dtype) for m in f.cost_maps],
                                  np.empty(self._capacity * h * w, f.grey.dtype))
        ids, maps, grey = self._growing[key]
        j = len(ids)
        if (j + 1) * h * w > grey.size:  # more frames than foreseen: twice the room (a copy, once in a while)
            maps = [np.concatenate([m, np.empty_like(m)]) for m in maps]
            grey = np.concatenate([grey, np.empty_like(grey)])
            for slot, k in enumerate(ids):
                self._view_into(self[k], slot, maps, grey)
            self._growing[key] = (ids, maps, grey)
        ids.append(i)
        for m, src in zip(maps, f.cost_maps):
            m[CHANNELS * j * h * w:CHANNELS * (j + 1) * h * w] = src.ravel()
        grey[j * h * w:(j + 1) * h * w] = f.grey.ravel()
        self._view_into(f, j, maps, grey)

    @staticmethod
    def _view_into(f: SceneFrame, j: int, maps: list[np.ndarray], grey: np.ndarray) -> None:
        """Frame f's own maps become views of slot j of the stacks: one copy in memory, not two (50 frames
        of a 1920x1200 camera are 1.4 GB per copy)."""
        h, w = f.grey.shape
        cut, cut_c = slice(j * h * w, (j + 1) * h * w), slice(CHANNELS * j * h * w, CHANNELS * (j + 1) * h * w)
        f.cost_maps, f.grey = [m[cut_c].reshape(CHANNELS, h, w) for m in maps], grey[cut].reshape(h, w)

    def stacked(self, ids: list[int]) -> tuple[list[np.ndarray], np.ndarray]:
        """(cost maps per scale, each (F * CHANNELS * H * W,) uint16, frame-major then channel; grey
        (F * H * W,) uint8) of frames ``ids`` (one camera model)."""
        key = tuple(ids)
        if key not in self._stacks:
            grown = self._growing.get(camera_key(self[ids[0]].camera)) if ids else None
            if grown is not None and grown[0] == list(ids):  # every frame of that camera, stacked as they came
                h, w = self[ids[0]].grey.shape
                n = len(ids) * h * w
                self._stacks[key] = ([m[:CHANNELS * n] for m in grown[1]], grown[2][:n])
            else:
                fs = [self[i] for i in ids]
                maps = [np.concatenate([f.cost_maps[k].ravel() for f in fs]) for k in range(len(fs[0].cost_maps))]
                grey = np.concatenate([f.grey.ravel() for f in fs])
                for j, f in enumerate(fs):
                    self._view_into(f, j, maps, grey)
                self._stacks[key] = (maps, grey)
        return self._stacks[key]


def prepare_frames(frames: list, intensity_steps: bool = False) -> Scene:
    """frames: (image_rgb (H, W, 3) uint8, camera, xyz_lidar (N, 3), intensity (N,) or None[, ring (N,) or
    None[, depth edges (E, 3) or None[, their kinds (E,) or None[, their half-spans (E, 3) or None]]]])
    tuples, or SceneFrames, or a Scene (returned as it is). Without rings, scan lines come from the
    geometry; without edges, they are found here (deskewed scans bring their own:
    calib.geometry.ego_motion.deskew_frame); edges given without kinds are matched against image edges of
    any orientation, and without spans each is read at its point alone. Edges found here include the scan's
    intensity steps where it has an intensity (``intensity_steps``; lidar_edges.scan_edges)."""
    if isinstance(frames, Scene):
        return frames
    out = Scene()
    for frame in frames:
        if isinstance(frame, SceneFrame):
            out.append(frame)
            continue
        image, camera, xyz, intensity, ring, edges, kinds, spans = (*frame, None, None, None, None)[:8]
        if np.asarray(image).shape[:2] != (camera.height, camera.width):
            raise InputError(f"image is {np.asarray(image).shape[:2]} (H, W) but its camera is "
                             f"{camera.height}x{camera.width}: pass the camera model of this image")
        given = _as_float(xyz, 3)  # kept as given (float32 from a scan: half the memory, the same values to the
        xyz = given.astype(np.float64, copy=False)  # compiled kernels, which widen them exactly)
        ok = np.all(np.isfinite(xyz), axis=1) & (row_norms(xyz) > MIN_RANGE_M)
        inten = None if intensity is None else _kept(_as_float(intensity), ok)
        grey = cv2.cvtColor(np.asarray(image).astype(np.uint8), cv2.COLOR_RGB2GRAY)
        if edges is None:
            lines = None if ring is None else np.asarray(ring).reshape(-1)[ok]
            edges, _, kinds, spans = scan_edges(xyz[ok], lines, inten, intensity_steps)
        edges = np.asarray(edges, np.float64).reshape(-1, 3)
        kinds = np.full(len(edges), -1, np.int64) if kinds is None else np.asarray(kinds, np.int64).reshape(-1)
        spans = None if spans is None else np.asarray(spans, np.float64).reshape(-1, 3)
        if len(kinds) != len(edges) or (spans is not None and len(spans) != len(edges)):
            raise InputError(f"{len(edges)} depth edges but {len(kinds)} edge kinds"
                             + ("" if spans is None else f" and {len(spans)} spans") + ": pass one of each per edge")
        out.append(SceneFrame(camera, edge_cost_maps(image), grey, _kept(given, ok), inten, edges, kinds, spans))
    return out


def _kept(values: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """values[ok], or the array itself where every one is kept: the scene then shares the scan's arrays
    (a worker's result pickles them once, and the parent holds one copy)."""
    return values if ok.all() else values[ok]


def _as_float(values, width: int = 0) -> np.ndarray:
    """float32 values as they are, anything else as float64: either way the exact values; as (N, width), or
    (N,) for width 0 (the same array object where it already is one)."""
    values = np.asarray(values)
    values = values if values.dtype == np.float32 else values.astype(np.float64)
    shaped = values.ndim == 2 and values.shape[1] == width if width else values.ndim == 1
    return values if shaped else values.reshape((-1, width) if width else -1)


__all__ = ["CHANNELS", "MAP_LEVELS", "SIDEWAYS", "UP_DOWN", "camera_key", "edge_cost_maps", "prepare_frames", "Scene", "SceneFrame"]
