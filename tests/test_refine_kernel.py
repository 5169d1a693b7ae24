"""The compiled edge cost (calib/refine_kernel.py) against the numpy projection and sampling it replaces."""

from __future__ import annotations

import numpy as np
import pytest

from calib.geometry.camera import project_points
from calib.geometry.se3 import make_T, so3_exp
from calib.refine_kernel import BLOCK, camera_code, edge_cost_sums, nid_of_histogram
from calib.refine_scene import CHANNELS, MAP_LEVELS, SIDEWAYS, UP_DOWN
from calib.types import CameraModel

K = np.array([[700.0, 0.3, 320.0], [0.0, 690.0, 240.0], [0.0, 0.0, 1.0]])
CAMERAS = {
    "none": CameraModel(K, np.zeros(5), 640, 480, "none"),
    "plumb_bob": CameraModel(K, np.array([-0.3, 0.12, 1e-3, -2e-3, -0.02]), 640, 480, "plumb_bob"),
    "rational": CameraModel(K, np.array([-0.3, 0.1, 1e-3, -2e-3, 0.01, 0.05, -0.01, 0.002]), 640, 480,
                            "rational_polynomial"),
    "equidistant": CameraModel(K, np.array([0.05, -0.01, 0.003, -0.001]), 640, 480, "equidistant"),
}


# ---------------------------------------------------------------- the numpy references the kernels replaced

def _project(T, xyz, camera):
    return project_points(xyz @ T[:3, :3].T + T[:3, 3], camera)[0]


def _sample_stack(flat, fid, uv, w, h, fill):
    """Bilinear samples of stacked (F, H, W) maps (flattened) at (N, 2) pixels of frames fid (N,)."""
    u = np.nan_to_num(uv[:, 0], nan=-10.0, posinf=-10.0, neginf=-10.0)
    v = np.nan_to_num(uv[:, 1], nan=-10.0, posinf=-10.0, neginf=-10.0)
    inside = (u >= 0) & (v >= 0) & (u <= w - 1) & (v <= h - 1)
    u0 = np.floor(np.clip(u, 0, w - 2)).astype(np.int64)  # clipped before the cast: no int overflow
    v0 = np.floor(np.clip(v, 0, h - 2)).astype(np.int64)
    fu, fv = np.clip(u - u0, 0, 1), np.clip(v - v0, 0, 1)
    i00 = fid * (h * w) + v0 * w + u0
    val = (flat[i00] * (1 - fu) * (1 - fv) + flat[i00 + 1] * fu * (1 - fv)
           + flat[i00 + w] * (1 - fu) * fv + flat[i00 + w + 1] * fu * fv)
    return np.where(inside, val, fill)


def _soft_hist(a, b, bins):
    """Joint histogram (bins, bins) of a, b in [0, 1] with linear (Parzen triangle) binning."""
    x, y = np.clip(a, 0, 1) * (bins - 1), np.clip(b, 0, 1) * (bins - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), bins - 2)
    y0 = np.minimum(np.floor(y).astype(np.int64), bins - 2)
    fx, fy = x - x0, y - y0
    h = np.zeros(bins * bins)
    for dx, wx in ((0, 1 - fx), (1, fx)):
        for dy, wy in ((0, 1 - fy), (1, fy)):
            h += np.bincount((x0 + dx) * bins + (y0 + dy), wx * wy, minlength=bins * bins)
    return h.reshape(bins, bins)


def _nid(a, b, bins):
    """(H(A,B) - I(A;B)) / H(A,B) of two samples, written out from the entropies."""
    p = _soft_hist(a, b, bins)
    p = p / p.sum()

    def ent(q):
        q = q[q > 0]
        return float(-(q * np.log(q)).sum())

    hxy = ent(p)
    return (hxy - (ent(p.sum(1)) + ent(p.sum(0)) - hxy)) / hxy


def _numpy_sums(T, xyz, fid, ch, flat, camera, n_frames, w, gsize=None):
    """The same from _sample_stack over the (frame, channel) maps as one stack; with gsize, each group of
    consecutive points (each holding its group's size) scores its lowest cost, once."""
    values = flat.astype(np.float64) / MAP_LEVELS
    uv = _project(T, xyz, camera)
    per = [_sample_stack(values, CHANNELS * fid + c, uv, camera.width, camera.height, 1.0) for c in range(CHANNELS)]
    any_edge = np.minimum(*per)
    cost = np.where(ch < 0, any_edge, (1 - w) * any_edge + w * np.where(ch == UP_DOWN, per[UP_DOWN], per[SIDEWAYS]))
    if gsize is not None and len(cost):
        starts, i = [], 0
        while i < len(cost):
            starts.append(i)
            i += int(gsize[i])
        cost, fid = np.minimum.reduceat(cost, starts), fid[starts]
    return np.bincount(fid, cost, minlength=n_frames), np.bincount(fid, minlength=n_frames)


def _groups_within_frames(fid, rng, largest=5):
    """(N,) group sizes for points grouped by frame: consecutive runs of 1..largest points, none across a
    frame change (as refine_points.spread_spans makes them), each point holding its group's size."""
    gsize = np.ones(len(fid), np.int64)
    i = 0
    while i < len(fid):
        size = int(rng.integers(1, largest + 1))
        end = i + 1
        while end < len(fid) and end - i < size and fid[end] == fid[i]:
            end += 1
        gsize[i:end] = end - i
        i = end
    return gsize


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_kernel_matches_the_numpy_projection_and_bilinear_sampling(name):
    camera = CAMERAS[name]
    rng = np.random.default_rng(3)
    n_frames = 3
    flat = rng.integers(0, MAP_LEVELS + 1, n_frames * CHANNELS * camera.height * camera.width).astype(np.uint16)
    # in view, outside the image, behind the camera, and exactly on the last pixel row/column
    xyz = np.c_[rng.uniform(-12, 12, 3000), rng.uniform(-6, 6, 3000), rng.uniform(-5, 30, 3000)]
    fid = np.sort(rng.integers(0, n_frames, len(xyz)))
    ch = rng.integers(-1, CHANNELS, len(xyz))  # any edge, up and down, sideways
    T = make_T(so3_exp([0.02, -0.03, 0.01]), [0.1, -0.05, 0.2])
    for oriented in (1.0, 0.3):  # its own channel alone (one read), and a blend with any edge
        s, n = edge_cost_sums(T, xyz, fid, ch, np.ones(len(xyz), np.int64), flat, camera.K, camera.width,
                              camera.height, *camera_code(camera), n_frames, oriented)
        s_ref, n_ref = _numpy_sums(T, xyz, fid, ch, flat, camera, n_frames, oriented)
        np.testing.assert_array_equal(n, n_ref)
        np.testing.assert_allclose(s, s_ref, rtol=1e-12, atol=1e-9)
    inside = (s_ref < n_ref)  # some points landed in the image, or the test proves nothing
    assert inside.all()


@pytest.mark.parametrize("count", [0, 1, BLOCK - 1, BLOCK, BLOCK + 1, 2 * BLOCK + 5])
def test_sampling_kernels_at_block_boundaries(count):
    """The kernels work in blocks of BLOCK points (pixels first, then the reads): any count, a frame
    change inside a block, and points off the image at either end of one score as in one pass."""
    from calib.refine_kernel import nid_histogram

    camera = CAMERAS["plumb_bob"]
    rng = np.random.default_rng(count)
    n_frames = 2
    flat = rng.integers(0, MAP_LEVELS + 1, n_frames * CHANNELS * camera.height * camera.width).astype(np.uint16)
    levels = rng.integers(0, 256, n_frames * camera.height * camera.width).astype(np.uint8)
    xyz = np.c_[rng.uniform(-8, 8, count), rng.uniform(-5, 5, count), rng.uniform(-2, 25, count)]
    fid = (np.arange(count) >= count // 3).astype(np.int64)
    ch = rng.integers(-1, CHANNELS, count)
    intensity = rng.uniform(0, 1, count)
    T = make_T(so3_exp([0.01, 0.02, -0.01]), [0.05, 0.0, 0.1])
    s, n = edge_cost_sums(T, xyz, fid, ch, np.ones(count, np.int64), flat, camera.K, camera.width, camera.height,
                          *camera_code(camera), n_frames, 1.0)
    s_ref, n_ref = _numpy_sums(T, xyz, fid, ch, flat, camera, n_frames, 1.0)
    np.testing.assert_array_equal(n, n_ref)
    np.testing.assert_allclose(s, s_ref, rtol=1e-12, atol=1e-9)
    gsize = _groups_within_frames(fid, rng)  # groups of span samples (refine_points.spread_spans), some across blocks
    s, n = edge_cost_sums(T, xyz, fid, ch, gsize, flat, camera.K, camera.width, camera.height, *camera_code(camera),
                          n_frames, 1.0)
    s_ref, n_ref = _numpy_sums(T, xyz, fid, ch, flat, camera, n_frames, 1.0, gsize)
    np.testing.assert_array_equal(n, n_ref)
    np.testing.assert_allclose(s, s_ref, rtol=1e-12, atol=1e-9)
    assert count < 2 * BLOCK or (gsize > 1).sum() > count // 3  # groups there, or the test proves nothing
    hist = nid_histogram(T, xyz, fid, intensity, levels, camera.K, camera.width, camera.height, *camera_code(camera), 16)
    grey = levels.astype(np.float32) / np.float32(255.0)
    b = _sample_stack(grey, fid, _project(T, xyz, camera), camera.width, camera.height, np.nan)
    seen = np.isfinite(b)
    np.testing.assert_allclose(hist.reshape(16, 16), _soft_hist(intensity[seen], b[seen], 16), rtol=1e-9, atol=1e-9)
    if count > BLOCK:  # points in view and out of it, or the test proves little
        assert 0 < seen.sum() < count


def test_plumb_bob_ignores_rational_terms():
    camera = CameraModel(K, np.array([-0.3, 0.1, 0.0, 0.0, 0.01, 0.5, 0.5, 0.5]), 640, 480, "plumb_bob")
    model, D = camera_code(camera)
    assert model == 1 and np.all(D[5:] == 0)
    assert camera_code(CAMERAS["none"])[0] == 0


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_one_pass_projection_matches_project_points(name):
    from calib.geometry.camera import project_points
    from calib.geometry.se3 import transform_points
    from calib.refine_kernel import project_transformed

    camera = CAMERAS[name]
    rng = np.random.default_rng(4)
    xyz = np.c_[rng.uniform(-12, 12, 2000), rng.uniform(-6, 6, 2000), rng.uniform(-5, 30, 2000)]
    T = make_T(so3_exp([0.02, -0.03, 0.01]), [0.1, -0.05, 0.2])
    uv, depth = project_transformed(T, xyz, camera.K, *camera_code(camera))
    uv_ref, depth_ref = project_points(transform_points(T, xyz), camera)
    np.testing.assert_allclose(depth, depth_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(np.isnan(uv), np.isnan(uv_ref))  # behind the camera: NaN in both
    ok = np.isfinite(uv_ref).all(1) & (np.abs(uv_ref).max(1) < 1e6)
    assert ok.sum() > 1000
    np.testing.assert_allclose(uv[ok], uv_ref[ok], rtol=1e-10, atol=1e-7)


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_nid_histogram_matches_the_numpy_sampling_and_soft_histogram(name):
    """The compiled joint histogram of intensity against image grey (uint8 levels read as level / 255 in
    float32, as the image's grey in [0, 1] was) is the soft histogram of the grey that bilinear sampling reads
    at the in-view points; and NID from it is the entropies' NID of the two samples."""
    from calib.refine_kernel import nid_histogram

    camera = CAMERAS[name]
    rng = np.random.default_rng(5)
    n_frames, bins = 3, 16
    levels = rng.integers(0, 256, n_frames * camera.height * camera.width).astype(np.uint8)
    grey = levels.astype(np.float32) / np.float32(255.0)
    xyz = np.c_[rng.uniform(-12, 12, 3000), rng.uniform(-6, 6, 3000), rng.uniform(-5, 30, 3000)]
    fid = np.sort(rng.integers(0, n_frames, len(xyz)))
    intensity = rng.uniform(0, 1, len(xyz))
    intensity[:5] = [0.0, 1.0, 1.0, 0.5, 0.0]  # the top and bottom bins' edges
    T = make_T(so3_exp([0.02, -0.03, 0.01]), [0.1, -0.05, 0.2])
    hist = nid_histogram(T, xyz, fid, intensity, levels, camera.K, camera.width, camera.height, *camera_code(camera),
                         bins)
    b = _sample_stack(grey, fid, _project(T, xyz, camera), camera.width, camera.height, np.nan)
    seen = np.isfinite(b)
    assert 100 < seen.sum() < len(xyz)  # some in view, some not, or the test proves nothing
    np.testing.assert_allclose(hist.reshape(bins, bins), _soft_hist(intensity[seen], b[seen], bins), rtol=1e-9,
                               atol=1e-9)
    assert abs(nid_of_histogram(hist.reshape(bins, bins)) - _nid(intensity[seen], b[seen], bins)) < 1e-12
    assert nid_of_histogram(np.zeros((bins, bins))) == 1.0


@pytest.mark.parametrize("name", sorted(CAMERAS))
@pytest.mark.parametrize("answer_b", [False, True])
def test_one_pass_culling_matches_projection_then_zbuffer(name, answer_b):
    """visible_inside is project_transformed + zbuffer_visible over both point sets + the margin test on
    the pixels, exactly (refinement's starts and scores cull with it)."""
    from calib.geometry.visibility import zbuffer_visible
    from calib.refine_kernel import project_transformed, visible_inside

    camera = CAMERAS[name]
    rng = np.random.default_rng(5)
    # a wall at 8 m behind a post at 4 m (hidden points), points outside the image and behind the camera
    wall = np.c_[rng.uniform(-6, 6, 20000), rng.uniform(-4, 4, 20000), np.full(20000, 8.0)]
    post = np.c_[rng.uniform(-0.5, 0.5, 3000), rng.uniform(-4, 4, 3000), np.full(3000, 4.0)]
    stray = np.c_[rng.uniform(-12, 12, 2000), rng.uniform(-6, 6, 2000), rng.uniform(-5, 30, 2000)]
    a, b = np.r_[wall[:1500], stray[:500]], np.r_[wall[1500:], post, stray[500:]]
    T = make_T(so3_exp([0.01, -0.02, 0.01]), [0.05, -0.02, 0.1])
    margin, min_depth = 7.5, 0.5
    got = visible_inside(T, a, b, camera.K, *camera_code(camera), camera.width, camera.height, margin, min_depth,
                         answer_b)
    uv, depth = project_transformed(T, np.r_[a, b], camera.K, *camera_code(camera))
    vis = zbuffer_visible(uv, depth, camera.width, camera.height, query=None if answer_b else len(a))
    uv, depth = uv[:len(vis)], depth[:len(vis)]
    with np.errstate(invalid="ignore"):
        inside = ((uv[:, 0] > margin) & (uv[:, 0] < camera.width - 1 - margin) & (uv[:, 1] > margin)
                  & (uv[:, 1] < camera.height - 1 - margin) & (depth > min_depth))
    np.testing.assert_array_equal(got, vis & inside)
    assert got.sum() > 100 and (inside & ~vis).sum() > 100  # some seen, some hidden behind the post


def test_compiled_perturb_is_se3_perturb():
    """refine_kernel.perturb_pose, Powell's step in one compiled call, is geometry.se3.perturb: rotations
    from zero (the small-angle branch) to past pi, translations of any size (bit for bit where numpy's 3 x 3
    products use OpenBLAS' fused order, as on the bench machine; within rounding anywhere)."""
    from calib.geometry.se3 import perturb
    from calib.refine_kernel import perturb_pose

    rng = np.random.default_rng(7)
    for scale in (0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.05, 1.0, 3.5):
        for _ in range(50):
            T = make_T(so3_exp(rng.normal(size=3)), rng.normal(size=3))
            d = np.r_[scale * rng.normal(size=3), rng.normal(size=3)]
            np.testing.assert_allclose(perturb_pose(T, d), perturb(T, d), rtol=0, atol=4e-16 * max(1.0, np.abs(d).max()))
