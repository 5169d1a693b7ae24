"""Seeds reproduce: the same (seed, index) gives the same sample; another seed or index does not."""

from __future__ import annotations

import numpy as np

from calib.sim.lidar import LIDAR_MODELS, beam_directions
from calib.sim.sampler import SimSampler
from calib.sim.world import make_world


def _small(seed: int) -> SimSampler:
    return SimSampler(seed, image_size=(48, 128), lidar_model="random", views_per_scene=3, column_scale=0.25,
                      nthreads=2)


def test_same_seed_same_sample_in_any_order() -> None:
    a, b = _small(11), _small(11)
    b.sample(4)  # a different access order must not change anything (scene cache, rng streams)
    for i in (0, 4):
        da, db = a.sample(i), b.sample(i)
        np.testing.assert_array_equal(da["image"], db["image"])
        np.testing.assert_array_equal(da["xyz"], db["xyz"])
        np.testing.assert_array_equal(da["intensity"], db["intensity"])
        np.testing.assert_array_equal(da["T_cam_lidar"], db["T_cam_lidar"])
        np.testing.assert_array_equal(da["K"], db["K"])


def test_other_seed_or_index_differs() -> None:
    a, c = _small(11), _small(12)
    d0, d1, e0 = a.sample(0), a.sample(1), c.sample(0)
    assert not np.allclose(d0["T_cam_lidar"], d1["T_cam_lidar"])
    assert not np.allclose(d0["T_cam_lidar"], e0["T_cam_lidar"])
    assert d0["image"].shape == (48, 128, 3) and d0["image"].dtype == np.uint8
    assert d0["xyz"].dtype == np.float32 and d0["xyz"].shape[1] == 3 and len(d0["intensity"]) == len(d0["xyz"])


def test_a_fixed_rig_takes_every_view_as_one_drive_does() -> None:
    """fixed_rig: every sample through that rig (its camera's image size), the scenes still varied."""
    rig = _small(11).rig(0)
    s = SimSampler(11, views_per_scene=3, column_scale=0.25, nthreads=2, fixed_rig=rig)
    d0, d3 = s.sample(0), s.sample(3)
    for d in (d0, d3):
        np.testing.assert_array_equal(d["T_cam_lidar"], rig.T_cam_lidar)
        assert d["image"].shape == (rig.camera.height, rig.camera.width, 3)
    assert not np.array_equal(d0["image"], d3["image"])


def test_world_is_reproducible_and_varied() -> None:
    v1 = make_world(5).mesh_at(0.0).arrays()
    v2 = make_world(5).mesh_at(0.0).arrays()
    v3 = make_world(6).mesh_at(0.0).arrays()
    np.testing.assert_array_equal(v1[0], v2[0])
    np.testing.assert_array_equal(v1[2], v2[2])
    assert v1[0].shape != v3[0].shape or not np.array_equal(v1[0], v3[0])
    assert len(np.unique(v1[2])) >= 12  # many materials in one street


def test_beam_layouts_match_the_datasheets() -> None:
    m = LIDAR_MODELS
    assert m["hdl64"].beams == 64 and np.isclose(m["hdl64"].elevations_deg.max(), 2.0)
    assert np.isclose(m["hdl64"].elevations_deg.min(), -24.33)
    assert m["vlp32c"].beams == 32 and m["vlp16"].beams == 16 and m["pandar40"].beams == 40
    assert m["os1-64"].beams == 64 and m["os1-128"].beams == 128
    d, t, ring = beam_directions(m["vlp16"])
    el = np.rad2deg(np.arcsin(d[:, 2]))
    assert np.isclose(el.min(), -15.0) and np.isclose(el.max(), 15.0) and len(d) == 16 * m["vlp16"].columns
    # livox: forward cone, non-repetitive (the next sweep covers other directions)
    a, _, _ = beam_directions(m["livox"], 0)
    b, _, _ = beam_directions(m["livox"], 1)
    assert np.all(a[:, 0] > np.cos(np.deg2rad(38))) and not np.allclose(a, b)


def test_torch_dataset_batches() -> None:
    import torch

    from calib.sim.dataset import SimDataset

    ds = SimDataset(3, length=4, num_points=2048, image_size=(48, 128), lidar_model="vlp16", column_scale=0.25,
                    nthreads=2)
    batch = torch.utils.data.default_collate([ds[0], ds[1]])
    assert batch["image"].shape == (2, 3, 48, 128) and batch["xyz"].shape == (2, 2048, 3)
    d = ds.sampler.sample(0)
    # the tensors are the sampler's arrays (subsampled points are points of the scan)
    assert torch.allclose(batch["T_cam_lidar"][0], torch.from_numpy(d["T_cam_lidar"]).float())
    pts = {tuple(p) for p in d["xyz"].tolist()}
    assert all(tuple(p) in pts for p in batch["xyz"][0, :50].tolist())
