import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib.errors import GeometryError
from calib.geometry import se3

vec3 = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)


@settings(max_examples=60, deadline=None)
@given(vec3)
def test_so3_exp_log_roundtrip(w):
    if np.linalg.norm(w) > np.pi - 1e-3:
        w = w / np.linalg.norm(w) * (np.pi - 1e-3)
    R = se3.so3_exp(w)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-10)
    assert np.allclose(se3.so3_log(R), w, atol=1e-6)


def test_so3_log_near_pi():
    w = np.array([0.0, 1.0, 1.0]) / np.sqrt(2) * (np.pi - 1e-6)
    assert np.allclose(se3.so3_exp(se3.so3_log(se3.so3_exp(w))), se3.so3_exp(w), atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(vec3, vec3)
def test_se3_exp_log_and_inverse(w, v):
    w = w * 0.9
    T = se3.se3_exp(np.concatenate([w, v]))
    assert np.allclose(se3.se3_exp(se3.se3_log(T)), T, atol=1e-8)
    assert np.allclose(se3.invert(T) @ T, np.eye(4), atol=1e-10)


def test_quaternion_matches_known_and_roundtrip():
    # 90 deg about z: (0, 0, sin45, cos45)
    R = se3.so3_exp([0, 0, np.pi / 2])
    assert np.allclose(se3.quat_xyzw_from_R(R), [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    rng = np.random.default_rng(0)
    for _ in range(50):
        R = se3.random_rotation(rng)
        assert np.allclose(se3.R_from_quat_xyzw(se3.quat_xyzw_from_R(R)), R, atol=1e-10)


def test_rpy_urdf_convention():
    r, p, y = 0.1, -0.4, 2.0
    R = se3.R_from_rpy(r, p, y)
    expect = se3.so3_exp([0, 0, y]) @ se3.so3_exp([0, p, 0]) @ se3.so3_exp([r, 0, 0])
    assert np.allclose(R, expect)
    assert np.allclose(se3.rpy_from_R(R), [r, p, y])


def test_optical_from_body_is_urdf_optical_joint():
    # The optical link under camera_link has rpy (-pi/2, 0, -pi/2): T_body_optical.
    T_body_optical = se3.make_T(se3.R_from_rpy(-np.pi / 2, 0, -np.pi / 2), np.zeros(3))
    assert np.allclose(se3.invert(T_body_optical), se3.T_OPTICAL_FROM_BODY, atol=1e-12)
    # body x (forward) is optical z
    assert np.allclose(se3.R_OPTICAL_FROM_BODY @ [1, 0, 0], [0, 0, 1])


def test_perturb_and_delta_between_are_inverse():
    rng = np.random.default_rng(1)
    T = se3.make_T(se3.random_rotation(rng), rng.normal(size=3))
    d = np.array([0.01, -0.02, 0.03, 0.1, 0.2, -0.3])
    assert np.allclose(se3.delta_between(T, se3.perturb(T, d)), d, atol=1e-12)


def test_check_rigid_rejects_scaled_rotation():
    T = np.eye(4)
    T[:3, :3] *= 1.1
    with pytest.raises(GeometryError, match="not a rigid"):
        se3.check_rigid(T, "prior")
    with pytest.raises(GeometryError, match="4x4"):
        se3.check_rigid(np.eye(3))
    assert se3.is_rigid(se3.T_CAM_LIDAR_FORWARD)


def test_nearest_rotation():
    rng = np.random.default_rng(2)
    R = se3.random_rotation(rng)
    assert np.allclose(se3.nearest_rotation(R + 1e-3 * rng.normal(size=(3, 3))), R, atol=3e-3)
    assert np.linalg.det(se3.nearest_rotation(-np.eye(3))) > 0
