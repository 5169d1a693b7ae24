import numpy as np

from calib.geometry import metrics
from calib.geometry.camera import project_points
from calib.geometry.pnp import refine_pnp, solve_pnp_ransac
from calib.geometry.se3 import make_T, random_rotation, so3_exp, transform_points
from calib.geometry.visibility import zbuffer_visible
from calib.types import CameraModel

CAM = CameraModel(np.array([[720.0, 0, 610], [0, 720, 185], [0, 0, 1]]), [-0.2, 0.05, 0, 0, 0], 1242, 375)


def _scene(rng, n=400):
    T = make_T(random_rotation(rng, 0.3), rng.normal(scale=0.5, size=3))
    xyz_cam = np.stack([rng.uniform(-8, 8, n), rng.uniform(-2, 2, n), rng.uniform(4, 40, n)], 1)
    xyz = transform_points(np.linalg.inv(T), xyz_cam)
    uv, _ = project_points(xyz_cam, CAM)
    return T, xyz, uv


def test_pnp_recovers_pose_with_outliers_and_noise():
    rng = np.random.default_rng(0)
    T, xyz, uv = _scene(rng)
    uv_noisy = uv + rng.normal(scale=0.5, size=uv.shape)
    out = rng.choice(len(uv), 120, replace=False)
    uv_noisy[out] = rng.uniform([0, 0], [1242, 375], size=(120, 2))
    res = solve_pnp_ransac(xyz, uv_noisy, CAM, reproj_px=4.0)
    assert res.success
    e = metrics.pose_errors(T, res.T_cam_lidar)
    assert e["rot_deg"] < 0.1 and e["trans_m"] < 0.05
    assert res.inliers[out].mean() < 0.1 and res.num_inliers > 250
    assert res.rmse_px < 1.0


def test_pnp_fails_cleanly_on_too_few_points():
    rng = np.random.default_rng(1)
    _, xyz, uv = _scene(rng, n=4)
    res = solve_pnp_ransac(xyz, uv, CAM)
    assert not res.success and "usable" in res.message


def test_refine_pnp_uses_weights():
    rng = np.random.default_rng(2)
    T, xyz, uv = _scene(rng, 200)
    uv_bad = uv.copy()
    uv_bad[:40] += 15.0  # biased group, down-weighted
    w = np.ones(200)
    w[:40] = 1e-4
    T0 = make_T(so3_exp([0.01, -0.01, 0.005]) @ T[:3, :3], T[:3, 3] + 0.05)
    T_ref = refine_pnp(xyz, uv_bad, CAM, T0, w)
    assert metrics.rotation_error_deg(T[:3, :3], T_ref[:3, :3]) < 0.02


def test_euler_sum_vs_geodesic():
    # A pure 1 deg rotation about x: both 1 deg. About (1,1,1): Euler sum exceeds geodesic.
    R = so3_exp(np.radians([1.0, 0, 0]))
    assert np.isclose(metrics.rotation_error_deg(np.eye(3), R), 1.0)
    assert np.isclose(metrics.rre_euler_sum_deg(np.eye(3), R), 1.0)
    R = so3_exp(np.radians(3.0) * np.ones(3) / np.sqrt(3))
    geo = metrics.rotation_error_deg(np.eye(3), R)
    eul = metrics.rre_euler_sum_deg(np.eye(3), R)
    assert np.isclose(geo, 3.0) and 1.70 < eul / geo < 1.76


def test_ir_rmse_rr_hand_computed():
    est = np.array([[0, 0], [3, 4], [0, 10.0]])
    true = np.zeros((3, 2))
    assert np.isclose(metrics.inlier_ratio(est, true, 6.0), 2 / 3)
    assert np.isclose(metrics.correspondence_rmse_px(est, true), np.sqrt((0 + 25 + 100) / 3))
    assert metrics.registration_recall(np.array([1.0, 2.0, 5.0, 0.5]), 3.0) == 0.75


def test_zbuffer_hides_background_behind_foreground():
    uv = np.array([[10.2, 10.2], [10.8, 10.9], [50, 50]])
    depth = np.array([5.0, 20.0, 20.0])
    vis = zbuffer_visible(uv, depth, 100, 100, radius_px=2)
    assert vis.tolist() == [True, False, True]


def test_zbuffer_query_answers_the_first_points_against_every_point():
    """query=k answers for the first k points only, and they are still hidden by points after them (the
    refinement asks about its depth-edge points in front of the whole scan)."""
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 100, size=(2000, 2))
    depth = rng.uniform(1, 50, size=2000)
    full = zbuffer_visible(uv, depth, 100, 100)
    part = zbuffer_visible(uv, depth, 100, 100, query=300)
    assert part.shape == (300,) and np.array_equal(part, full[:300]) and not part.all()
    # a query point hidden only by a later point: still hidden
    uv2 = np.array([[10.5, 10.5], [10.6, 10.4]])
    assert zbuffer_visible(uv2, np.array([20.0, 5.0]), 100, 100, query=1).tolist() == [False]
    assert zbuffer_visible(uv2, np.array([20.0, 5.0]), 100, 100, query=0).shape == (0,)


def test_pnp_refuses_inliers_bunched_on_one_pixel():
    rng = np.random.default_rng(3)
    _, xyz, _ = _scene(rng, 60)
    uv = np.tile([[300.0, 200.0]], (60, 1)) + rng.normal(scale=0.01, size=(60, 2))
    res = solve_pnp_ransac(xyz, uv, CAM)
    assert not res.success and "degenerate" in res.message
