"""The refinement objective's inner loop, compiled: project depth-edge points and read the edge cost maps.

refine._objective is called ~2000 times per Powell solve and a run makes ~15 solves; as numpy (a dozen
temporaries per call over 20000 points) it was most of stage 4's time. This is the same arithmetic, one
pass per point, compiled once by numba (cached on disk after the first run). calib.geometry.camera is
the reference: the projection matches project_points (OpenCV's models); tests/test_refine_kernel.py holds
them equal, and the sampling and NID's histogram equal to the numpy they replaced (kept there).

Also here, the same projection fused with geometry.visibility's z-buffer: the occlusion culling at each
refinement start and score (visible_inside) and run.rrd's overlays (visible_in_image), each equal to
project_transformed followed by zbuffer_visible, without the (N, 2) temporaries between them.
"""

from __future__ import annotations

import numpy as np

from calib._jit import compiled, fma, libm_pow, prefetch
from calib.geometry.visibility import RADIUS_PX, REL_TOL, zbuffer_put, zbuffer_sees
from calib.refine_scene import CHANNELS, MAP_LEVELS
from calib.types import CameraModel

# distortion model codes for the kernel
_NONE, _RADTAN, _EQUIDISTANT = 0, 1, 2
BLOCK = 32  # points per block in the sampling kernels: each block's map rows are prefetched before any is read,
# so the cache misses overlap instead of stalling one point at a time. One evaluation on 50 frames, edges
# 0.41 -> 0.34 ms, edges + NID 1.14 -> 0.85 ms (tools/bench_objective.py --frames 50; 8, 16, 64 within 10 %)
_SCALE = 1.0 / MAP_LEVELS  # uint16 map value -> cost in [0, 1]
_GREY = np.arange(256).astype(np.float32) / np.float32(255.0)  # uint8 grey level -> grey in [0, 1], as float32:
# the values the float32 grey image held, read from a 4x smaller stack (NID's histogram: ~20 % sooner)


def camera_code(camera: CameraModel) -> tuple[int, np.ndarray]:
    """(model code, 8 coefficients) for edge_cost_sums: radtan = plumb_bob (k4-k6 zero) or rational."""
    d = np.zeros(8)
    if not camera.is_distorted:
        return _NONE, d
    m = min(8, camera.D.size)
    d[:m] = camera.D[:m]
    if camera.distortion_model == "equidistant":
        return _EQUIDISTANT, d
    if camera.distortion_model == "plumb_bob":
        d[5:] = 0.0
    return _RADTAN, d


@compiled
def _distort(x, y, model, D):  # pragma: no cover (compiled): calib.geometry.camera.distort_normalized
    if model == 1:
        r2 = x * x + y * y
        radial = (1 + r2 * (D[0] + r2 * (D[1] + r2 * D[4]))) / (1 + r2 * (D[5] + r2 * (D[6] + r2 * D[7])))
        return (x * radial + 2 * D[2] * x * y + D[3] * (r2 + 2 * x * x),
                y * radial + D[2] * (r2 + 2 * y * y) + 2 * D[3] * x * y)
    if model == 2:
        r = np.sqrt(x * x + y * y)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1 + t2 * (D[0] + t2 * (D[1] + t2 * (D[2] + t2 * D[3]))))
        s = theta_d / max(r, 1e-12) if r > 1e-12 else 1.0
        return x * s, y * s
    return x, y


@compiled
def project_transformed(T, xyz, K, model, D):  # pragma: no cover (compiled)
    """(uv (N, 2), depth (N,)) of T @ xyz: project_points(transform_points(T, xyz)) in one pass (NaN pixels
    behind the camera)."""
    n = xyz.shape[0]
    uv = np.empty((n, 2))
    depth = np.empty(n)
    for i in range(n):
        X, Y, Z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
        zc = T[2, 0] * X + T[2, 1] * Y + T[2, 2] * Z + T[2, 3]
        depth[i] = zc
        if not zc > 1e-9:
            uv[i, 0] = np.nan
            uv[i, 1] = np.nan
            continue
        x, y = _distort((T[0, 0] * X + T[0, 1] * Y + T[0, 2] * Z + T[0, 3]) / zc,
                        (T[1, 0] * X + T[1, 1] * Y + T[1, 2] * Z + T[1, 3]) / zc, model, D)
        uv[i, 0] = K[0, 0] * x + K[0, 1] * y + K[0, 2]
        uv[i, 1] = K[1, 1] * y + K[1, 2]
    return uv, depth


@compiled
def visible_inside(T, xyz_a, xyz_b, K, model, D, width, height, margin, min_depth, answer_b):  # pragma: no cover
    """Bool (A,) or (A + B,) with answer_b: the points of ``xyz_a`` (then ``xyz_b``) under T that project more
    than ``margin`` px inside the image, deeper than ``min_depth``, and not hidden in the z-buffer of all
    A + B points (geometry.visibility, RADIUS_PX / REL_TOL). project_transformed then zbuffer_visible on
    the concatenated points, and the margin test on their pixels, in one pass with no (N, 2) temporaries."""
    na = xyz_a.shape[0]
    n = na + xyz_b.shape[0]
    nq = n if answer_b else na
    u, v, d = np.empty(nq), np.empty(nq), np.empty(nq)
    ok = np.zeros(nq, np.bool_)
    zbuf = np.full((height, width), np.inf)
    for i in range(n):
        if i < na:
            X, Y, Z = xyz_a[i, 0], xyz_a[i, 1], xyz_a[i, 2]
        else:
            X, Y, Z = xyz_b[i - na, 0], xyz_b[i - na, 1], xyz_b[i - na, 2]
        zc = T[2, 0] * X + T[2, 1] * Y + T[2, 2] * Z + T[2, 3]
        if not zc > 1e-9:
            continue  # NaN pixels: in no z-buffer cell, never inside
        x, y = _distort((T[0, 0] * X + T[0, 1] * Y + T[0, 2] * Z + T[0, 3]) / zc,
                        (T[1, 0] * X + T[1, 1] * Y + T[1, 2] * Z + T[1, 3]) / zc, model, D)
        pu = K[0, 0] * x + K[0, 1] * y + K[0, 2]
        pv = K[1, 1] * y + K[1, 2]
        entered = zbuffer_put(zbuf, pu, pv, zc)
        if i < nq:
            u[i], v[i], d[i] = pu, pv, zc
            ok[i] = (entered and pu > margin and pu < width - 1 - margin and pv > margin and pv < height - 1 - margin
                     and zc > min_depth)
    for i in range(nq):
        if ok[i]:
            ok[i] = zbuffer_sees(zbuf, u[i], v[i], d[i], RADIUS_PX, REL_TOL)
    return ok


@compiled
def visible_in_image(T, xyz, K, model, D, width, height, min_depth):  # pragma: no cover (compiled)
    """(uv (N, 2), depth (N,), visible (N,) bool) of T @ xyz: project_transformed, then of the points
    in_image and deeper than ``min_depth``, those the z-buffer of only those points does not hide
    (zbuffer_visible on them), in one pass (run.rrd's overlays: 4 per frame)."""
    n = xyz.shape[0]
    uv, depth = project_transformed(T, xyz, K, model, D)
    keep = np.zeros(n, np.bool_)
    zbuf = np.full((height, width), np.inf)
    for i in range(n):
        u, v = uv[i, 0], uv[i, 1]
        if (np.isfinite(u) and np.isfinite(v) and u >= 0 and v >= 0 and u < width and v < height
                and depth[i] > min_depth):
            keep[i] = zbuffer_put(zbuf, u, v, depth[i])
    for i in range(n):
        if keep[i]:
            keep[i] = zbuffer_sees(zbuf, uv[i, 0], uv[i, 1], depth[i], RADIUS_PX, REL_TOL)
    return uv, depth, keep


@compiled
def _bilinear(flat, j, w, fu, fv):  # pragma: no cover (compiled)
    return (flat[j] * (1 - fu) * (1 - fv) + flat[j + 1] * fu * (1 - fv)
            + flat[j + w] * (1 - fu) * fv + flat[j + w + 1] * fu * fv)


@compiled
def edge_cost_sums(T, xyz, fid, ch, gsize, flat, K, width, height, model, D, n_frames, oriented):  # pragma: no cover
    """Per-frame sums and counts of the bilinear cost at each projected point: of the uint16 maps ``flat``
    (refine_scene.Scene.stacked: frame-major, then CHANNELS), oriented x its own channel ``ch`` +
    (1 - oriented) x the lower of both (any edge; ch -1: that alone); 1 (the truncation value) for points
    behind the camera or outside [0, w-1] x [0, h-1], as refine._objective scores them.

    ``gsize``: consecutive points form groups (each point holds its group's size; 1: a point alone), one
    contour's samples along the span it may lie on (refine_points.spread_spans); a group adds the lowest of its
    points' costs, and counts once. With every group of one, the same bits as each point alone.

    In blocks of BLOCK points: first each one's pixel, its map rows prefetched; then the reads and sums, in
    point order (the same arithmetic in the same order as one pass: the same bits). nid_histogram writes
    the same pixel code out again on purpose: as one shared compiled helper (the same bits) both kernels ran
    1.4-2.5x slower, inlined by numba or not (docs/results.md, session 11)."""
    sums = np.zeros(n_frames)
    counts = np.zeros(n_frames, dtype=np.int64)
    w, h = width, height
    hw = h * w
    one_read = oriented >= 1.0
    at, fus, fvs = np.empty(BLOCK, np.int64), np.empty(BLOCK), np.empty(BLOCK)  # at: map index, -1 off-image
    cur, acc, cnt = -1, 0.0, 0  # points come grouped by frame: accumulate locally, flush on a new frame
    left, low = 0, 0.0  # points still to come in the current group, the lowest cost of it so far
    n = xyz.shape[0]
    for start in range(0, n, BLOCK):
        stop = min(start + BLOCK, n)
        for i in range(start, stop):
            k = i - start
            at[k] = -1
            X, Y, Z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
            xc = T[0, 0] * X + T[0, 1] * Y + T[0, 2] * Z + T[0, 3]
            yc = T[1, 0] * X + T[1, 1] * Y + T[1, 2] * Z + T[1, 3]
            zc = T[2, 0] * X + T[2, 1] * Y + T[2, 2] * Z + T[2, 3]
            if not zc > 1e-9:
                continue
            x, y = _distort(xc / zc, yc / zc, model, D)
            u = K[0, 0] * x + K[0, 1] * y + K[0, 2]
            v = K[1, 1] * y + K[1, 2]
            if not (u >= 0 and v >= 0 and u <= w - 1 and v <= h - 1):
                continue
            u0 = min(max(int(np.floor(u)), 0), w - 2)
            v0 = min(max(int(np.floor(v)), 0), h - 2)
            fus[k] = min(max(u - u0, 0.0), 1.0)
            fvs[k] = min(max(v - v0, 0.0), 1.0)
            j = CHANNELS * fid[i] * hw + v0 * w + u0
            at[k] = j
            c = ch[i]
            for channel in range(CHANNELS):
                if channel == c or not (c >= 0 and one_read):
                    prefetch(flat, j + channel * hw)
                    prefetch(flat, j + channel * hw + w)
        for i in range(start, stop):
            k = i - start
            f = fid[i]
            if f != cur:
                if cur >= 0:
                    sums[cur] += acc
                    counts[cur] += cnt
                cur, acc, cnt = f, 0.0, 0
            j = at[k]
            if j < 0:
                cost = 1.0
            else:
                fu, fv = fus[k], fvs[k]
                c = ch[i]
                if c >= 0 and one_read:  # its own channel alone: one read
                    cost = _bilinear(flat, j + c * hw, w, fu, fv) * _SCALE
                else:
                    a, b = _bilinear(flat, j, w, fu, fv), _bilinear(flat, j + hw, w, fu, fv)
                    cost = min(a, b)
                    if c >= 0:
                        cost = (1.0 - oriented) * cost + oriented * (a if c == 0 else b)
                    cost = cost * _SCALE
            if left == 0:
                left, low = gsize[i], cost
            elif cost < low:
                low = cost
            left -= 1
            if left <= 0:
                left = 0
                acc += low
                cnt += 1
    if cur >= 0:
        sums[cur] += acc
        counts[cur] += cnt
    return sums, counts


@compiled
def _matmul3(A, B, out):  # pragma: no cover (compiled)
    """out[:3, :3] = A[:3, :3] @ B[:3, :3] with numpy's bits (its matmul's OpenBLAS order: calib._jit.fma)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = fma(A[i, 2], B[2, j], fma(A[i, 1], B[1, j], A[i, 0] * B[0, j]))


@compiled
def perturb_pose(T, d):  # pragma: no cover (compiled)
    """geometry.se3.perturb(T, d) in its own arithmetic, step by step (Rodrigues as se3.so3_exp, then
    exp(w) @ R and t + v): the same bits where numpy's 3 x 3 products use OpenBLAS' fused order, as here
    (tests/test_refine_kernel.py), without ~20 us of numpy calls on 3 x 3 arrays."""
    w0, w1, w2 = d[0], d[1], d[2]
    theta = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    W = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    if theta < 1e-8:
        a, b = 1.0, 0.5
    else:
        a, b = np.sin(theta) / theta, (1 - np.cos(theta)) / libm_pow(theta, 2.0)
    bWW = np.empty((3, 3))
    _matmul3(b * W, W, bWW)
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            E[i, j] = ((1.0 if i == j else 0.0) + a * W[i, j]) + bWW[i, j]
    out = np.zeros((4, 4))
    _matmul3(E, T, out)
    for i in range(3):
        out[i, 3] = T[i, 3] + d[3 + i]
    out[3, 3] = 1.0
    return out


@compiled
def step_pose(z, lim, unit, T0):  # pragma: no cover (compiled)
    """perturb(T0, clip(z[:6], -lim, lim) * unit): a solve's step (its units) as a pose."""
    d = np.empty(6)
    for i in range(6):
        d[i] = min(max(z[i], -lim[i]), lim[i]) * unit[i]
    return perturb_pose(T0, d)


@compiled
def frame_means(sums, counts, n_frames):  # pragma: no cover (compiled)
    """edge_cost_sums' per-frame sums over counts, of the frames with points in view, in frame order."""
    out = np.empty(n_frames)
    k = 0
    for f in range(n_frames):
        if counts[f] > 0:
            out[k] = sums[f] / counts[f]
            k += 1
    return out[:k]


@compiled
def perturbed_edge_means(z, lim, unit, T0, xyz, fid, ch, gsize, flat, K, width, height, model, D, n_frames,
                         oriented):  # pragma: no cover (compiled)
    """The mean edge cost of each frame that has points in view, at perturb(T0, clip(z, -lim, lim) * unit):
    refine._optimise's step (its solve's units) and edge_cost_sums in one call. The objective of one
    camera's frames on image edges alone is their mean (refine._objective: the same bits)."""
    sums, counts = edge_cost_sums(step_pose(z, lim, unit, T0), xyz, fid, ch, gsize, flat, K, width, height, model, D,
                                  n_frames, oriented)
    return frame_means(sums, counts, n_frames)


@compiled
def nid_histogram(T, xyz, fid, intensity, grey, K, width, height, model, D, bins):  # pragma: no cover (compiled)
    """The (bins * bins,) joint histogram of LiDAR intensity (in [0, 1]) against the bilinear image grey
    ``grey`` (uint8 levels, read as _GREY; refine_scene.Scene.stacked: frame-major) at each point projected
    into its frame, with linear (Parzen triangle) binning; points behind the camera or outside
    [0, w-1] x [0, h-1] are left out. Each point adds weight 1, so the sum is the point count
    (nid_of_histogram reads it). In blocks, as edge_cost_sums: pixels and prefetches, then the histogram
    in point order."""
    hist = np.zeros(bins * bins)
    w, h = width, height
    top = bins - 1
    at, fus, fvs = np.empty(BLOCK, np.int64), np.empty(BLOCK), np.empty(BLOCK)  # at: grey index, -1 left out
    n = xyz.shape[0]
    for start in range(0, n, BLOCK):
        stop = min(start + BLOCK, n)
        for i in range(start, stop):
            k = i - start
            at[k] = -1
            X, Y, Z = xyz[i, 0], xyz[i, 1], xyz[i, 2]
            zc = T[2, 0] * X + T[2, 1] * Y + T[2, 2] * Z + T[2, 3]
            if not zc > 1e-9:
                continue
            x, y = _distort((T[0, 0] * X + T[0, 1] * Y + T[0, 2] * Z + T[0, 3]) / zc,
                            (T[1, 0] * X + T[1, 1] * Y + T[1, 2] * Z + T[1, 3]) / zc, model, D)
            u = K[0, 0] * x + K[0, 1] * y + K[0, 2]
            v = K[1, 1] * y + K[1, 2]
            if not (u >= 0 and v >= 0 and u <= w - 1 and v <= h - 1):
                continue
            u0 = min(max(int(np.floor(u)), 0), w - 2)
            v0 = min(max(int(np.floor(v)), 0), h - 2)
            fus[k] = min(max(u - u0, 0.0), 1.0)
            fvs[k] = min(max(v - v0, 0.0), 1.0)
            j = fid[i] * (h * w) + v0 * w + u0
            at[k] = j
            prefetch(grey, j)
            prefetch(grey, j + w)
        for i in range(start, stop):
            k = i - start
            j = at[k]
            if j < 0:
                continue
            fu, fv = fus[k], fvs[k]
            g = (_GREY[grey[j]] * (1 - fu) * (1 - fv) + _GREY[grey[j + 1]] * fu * (1 - fv)
                 + _GREY[grey[j + w]] * (1 - fu) * fv + _GREY[grey[j + w + 1]] * fu * fv)
            a = min(max(intensity[i], 0.0), 1.0) * top
            b = min(max(g, 0.0), 1.0) * top
            a0 = min(int(np.floor(a)), bins - 2)
            b0 = min(int(np.floor(b)), bins - 2)
            fa, fb = a - a0, b - b0
            j = a0 * bins + b0
            hist[j] += (1 - fa) * (1 - fb)
            hist[j + 1] += (1 - fa) * fb
            hist[j + bins] += fa * (1 - fb)
            hist[j + bins + 1] += fa * fb
    return hist


def nid_of_histogram(hist: np.ndarray) -> float:
    """nid from a (bins, bins) joint histogram (each sample adding weight 1); 1 for fewer than 10 samples."""
    total = float(hist.sum())
    if total < 10 - 1e-6:
        return 1.0
    p = hist / total
    px, py = p.sum(1), p.sum(0)

    def ent(q: np.ndarray) -> float:
        q = q[q > 0]
        return float(-(q * np.log(q)).sum())

    hxy = ent(p)
    mi = ent(px) + ent(py) - hxy
    return (hxy - mi) / hxy if hxy > 0 else 1.0
