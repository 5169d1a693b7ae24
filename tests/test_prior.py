import numpy as np
import pytest

from calib.errors import InputError
from calib.geometry.se3 import T_CAM_LIDAR_FORWARD, invert, make_T
from calib.prior import prior_from_numbers, prior_from_tf, resolve_prior


def test_numbers_are_camera_pose_in_lidar_frame_urdf_rpy():
    # the optical frame of a forward camera is rpy (-90, 0, -90) under an x-forward LiDAR
    T = prior_from_numbers("0 0 0 -90 0 -90")
    assert np.allclose(T, T_CAM_LIDAR_FORWARD, atol=1e-12)
    T = prior_from_numbers("0.5, 0.1, -0.2, -90, 0, -90")
    assert np.allclose(invert(T)[:3, 3], [0.5, 0.1, -0.2])


@pytest.mark.parametrize("bad", ["1 2 3", "a b c d e f", "0 0 0 0 0 nan"])
def test_bad_numbers_give_one_clear_line(bad):
    with pytest.raises(InputError, match="x y z roll pitch yaw"):
        prior_from_numbers(bad)


def test_tf_either_direction_and_missing_chain():
    T = make_T(np.eye(3), [1, 2, 3])
    assert np.allclose(prior_from_tf({("cam", "lidar"): T}, "lidar", "cam"), T)
    assert np.allclose(prior_from_tf({("lidar", "cam"): T}, "lidar", "cam"), invert(T))
    with pytest.raises(InputError, match="no chain"):
        prior_from_tf({("base", "lidar"): T}, "lidar", "cam")


def test_resolve_prior_file_missing_and_none():
    assert resolve_prior(None) is None
    with pytest.raises(InputError, match="no such file"):
        resolve_prior("nothere.yaml")
