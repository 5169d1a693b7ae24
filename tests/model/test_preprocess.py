"""Network-size resizing keeps intrinsics consistent; intensity normalisation makes sensors alike."""

import numpy as np
import pytest

from calib.geometry.camera import project_points
from calib.model.preprocess import (
    network_size,
    normalize_intensity,
    resize_image,
    sample_points,
    uv_net_to_original,
)
from calib.types import CameraModel


@pytest.mark.parametrize("w,h", [(1242, 375), (1920, 1200), (1600, 900), (512, 160)])
def test_resize_maps_projections_back_to_original_pixels(w, h):
    cam = CameraModel(np.array([[0.8 * w, 0, w / 2 + 3], [0, 0.8 * w, h / 2 - 2], [0, 0, 1]]),
                      np.array([-0.1, 0.01, 0.001, 0.0005, 0.0]), w, h, "plumb_bob")
    img = np.zeros((h, w, 3), np.uint8)
    img_net, cam_net, scale = resize_image(img, cam, 160 * 512, 16)
    assert img_net.shape[0] % 16 == 0 and img_net.shape[1] % 16 == 0
    assert abs(img_net.shape[0] * img_net.shape[1] - 160 * 512) < 0.15 * 160 * 512
    assert abs(img_net.shape[1] / img_net.shape[0] - w / h) < 0.2 * w / h  # aspect kept
    xyz = np.random.default_rng(0).uniform([-5, -2, 5], [5, 2, 30], (50, 3))
    uv, _ = project_points(xyz, cam)
    uv_net, _ = project_points(xyz, cam_net)
    assert np.allclose(uv_net_to_original(uv_net, scale), uv, atol=1e-6)


def test_network_size_multiples():
    assert network_size(1242, 375, 160 * 512, 16) == (528, 160)
    assert network_size(1600, 900, 160 * 512, 16) == (384, 208)


def test_intensity_normalisation_is_scale_free():
    raw = np.random.default_rng(1).gamma(2.0, 10.0, 1000)
    a = normalize_intensity(raw, 1000)  # e.g. 0-255 units
    b = normalize_intensity(raw / 255.0, 1000)  # the same returns in [0, 1]
    c = normalize_intensity(np.sqrt(raw) * 1000, 1000)  # a monotonic recalibration
    assert np.array_equal(a, b) and np.array_equal(a, c)
    assert a.min() == 0.0 and a.max() == 1.0
    assert np.all(normalize_intensity(None, 5) == 0.5)


def test_sample_points_range_and_count():
    rng = np.random.default_rng(2)
    xyz = rng.uniform(-100, 100, (20000, 3)).astype(np.float32)
    pts, inten, idx = sample_points(xyz, None, 2048, 0.5, 80.0, rng)
    assert pts.shape == (2048, 3) and inten.shape == (2048,)
    assert np.all(np.linalg.norm(pts, axis=1) < 80.0)
    assert np.array_equal(pts, xyz[idx])


def test_empty_scan_is_a_clear_value_error_not_a_crash():
    import numpy as np
    import pytest

    from calib.model.preprocess import normalize_intensity, sample_points

    assert normalize_intensity(np.zeros(0), 0).shape == (0,)
    with pytest.raises(ValueError, match="no finite points"):
        sample_points(np.zeros((0, 3)), np.zeros(0), 128, 0.2, 80.0, np.random.default_rng(0))
