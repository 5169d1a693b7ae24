"""Ground truth is exact: LiDAR points project onto the pixels that see the same surface."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError
from calib.geometry.camera import pixel_rays, project_lidar
from calib.geometry.se3 import invert
from calib.sim.render import SimScene
from calib.sim.rig import get_rig, small
from calib.sim.sampler import SimSampler
from calib.sim.sequence import simulate_drive


def _cast_depth(scene: SimScene, camera, T_world_cam: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Camera z-depth of the surface seen through each (sub-pixel) uv."""
    d_c = pixel_rays(uv, camera)
    d_w = d_c @ T_world_cam[:3, :3].T
    hit = scene.cast(np.broadcast_to(T_world_cam[:3, 3], d_w.shape), d_w)
    return hit["t"] * d_c[:, 2]


@pytest.fixture(scope="module")
def sampler() -> SimSampler:
    return SimSampler(seed=7, image_size=(96, 256), lidar_model=("vlp16", "os1-64", "livox", "hdl64"),
                      views_per_scene=4, return_depth=True, column_scale=0.5, nthreads=2)


@pytest.mark.parametrize("index", [0, 1, 2, 3, 5])
def test_points_project_onto_their_surface(sampler: SimSampler, index: int) -> None:
    d = sampler.sample(index)
    cam = d["camera"]
    uv, depth, ok = project_lidar(d["T_cam_lidar"], d["xyz"], cam)
    assert ok.sum() > 100, "too few points in view to test"
    # 1) exact: the camera ray through the projected sub-pixel sees the point's surface at the point's depth
    world, scene = sampler.scene(d["scene"])
    T_world_cam = d["T_world_lidar"] @ invert(d["T_cam_lidar"])
    z_cam = _cast_depth(scene, cam, T_world_cam, uv[ok])
    err = np.abs(z_cam - depth[ok])
    # range noise is 2-3 cm (3 sigma < 0.1 m); points the camera cannot see (parallax occlusion) fail
    assert np.mean(err < 0.1 + 0.002 * depth[ok]) > 0.9, np.percentile(err, [50, 90])
    # 2) the rendered depth image at the nearest pixel agrees too (pixel quantisation: relative tolerance)
    px = np.round(uv[ok]).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < cam.width) & (px[:, 1] >= 0) & (px[:, 1] < cam.height)
    z_img = d["depth"][px[inside, 1], px[inside, 0]]
    rel = np.abs(z_img - depth[ok][inside]) / depth[ok][inside]
    assert np.mean(rel < 0.05) > 0.75


def test_a_wrong_extrinsic_fails_the_check(sampler: SimSampler) -> None:
    """The check above can fail: a 2 deg / 20 cm error in T_cam_lidar breaks the agreement."""
    d = sampler.sample(0)
    cam = d["camera"]
    from calib.geometry.se3 import perturb

    T_bad = perturb(d["T_cam_lidar"], np.r_[np.deg2rad([2.0, -2.0, 1.0]), 0.2, 0.0, -0.1])
    uv, depth, ok = project_lidar(T_bad, d["xyz"], cam)
    world, scene = sampler.scene(d["scene"])
    T_world_cam = d["T_world_lidar"] @ invert(d["T_cam_lidar"])
    err = np.abs(_cast_depth(scene, cam, T_world_cam, uv[ok]) - depth[ok])
    assert np.mean(err < 0.1 + 0.002 * depth[ok]) < 0.7


def _pixel_agreement(frame) -> float:
    uv, depth, ok = project_lidar(frame.T_cam_lidar_gt, frame.cloud.xyz, frame.camera)
    px = np.round(uv[ok]).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < frame.camera.width) & (px[:, 1] >= 0) & (px[:, 1] < frame.camera.height)
    z_img = frame.meta["depth"][px[inside, 1], px[inside, 0]]
    return float(np.mean(np.abs(z_img - depth[ok][inside]) < 0.03 * depth[ok][inside] + 0.05))


def test_sequence_frames_are_exact_when_parked_and_misaligned_with_a_time_offset() -> None:
    """Parked vehicle: points agree with the image's surfaces. Driving at 15 m/s with a 100 ms LiDAR-camera
    offset and no compensation: they agree much less (the offset is really in the data)."""
    rig = small()
    parked = next(simulate_drive(3, 1, rig, speed_mps=0.0, column_scale=0.5, nthreads=2, keep_depth=True))
    np.testing.assert_allclose(parked.meta["T_world_cam"], parked.meta["T_world_lidar"] @ invert(parked.T_cam_lidar_gt),
                               atol=1e-9)
    assert parked.gap_ns == 0
    good = _pixel_agreement(parked)
    assert good > 0.85
    late = next(simulate_drive(3, 1, rig, speed_mps=15.0, time_offset_ms=100.0, column_scale=0.5, nthreads=2,
                               keep_depth=True))
    assert late.gap_ns == 100_000_000
    assert _pixel_agreement(late) < good - 0.1


def test_motion_distortion_bends_only_the_sweep_ends() -> None:
    """With a moving rig, points measured near the exposure (time_s ~ 0) still land on their surfaces;
    those from the sweep's ends agree less (that is the distortion a deskewing step must remove)."""
    s = SimSampler(seed=2, image_size=(96, 256), lidar_model="vlp32c", views_per_scene=4, return_depth=True,
                   column_scale=0.5, nthreads=2, motion_distortion=True)
    near, ends = [], []
    for index in range(4):
        d = s.sample(index)
        uv, depth, ok = project_lidar(d["T_cam_lidar"], d["xyz"], d["camera"])
        _, scene = s.scene(d["scene"])
        T_world_cam = d["T_world_lidar"] @ invert(d["T_cam_lidar"])
        good = np.abs(_cast_depth(scene, d["camera"], T_world_cam, uv[ok]) - depth[ok]) < 0.1 + 0.002 * depth[ok]
        t = np.abs(d["time_s"][ok])
        near.append(good[t < 0.01])
        ends.append(good[t > 0.04])
    near, ends = np.concatenate(near), np.concatenate(ends)
    assert near.size > 200 and near.mean() > 0.85
    if ends.size > 200:  # the camera may not see the sweep's ends at all (they face backwards)
        assert ends.mean() < near.mean()


@pytest.mark.parametrize("name, looks_along, lever_m", [
    ("kitti_like", (1, 0, 0), (0.2, 0.45)), ("side", (0, 1, 0), (0.2, 0.45)),
    ("rear", (-1, 0, 0), (0.2, 0.45)), ("rear_far", (-1, 0, 0), (0.9, 1.5))])
def test_rig_presets_point_the_camera_where_their_names_say(name: str, looks_along, lever_m) -> None:
    """The held-out mounts of docs/results.md (session 15): the optical axis (camera z) in the vehicle frame
    within 10 deg of the named direction, looking a little down, and the lever arm to the LiDAR: within the
    co-located start's reach (RunConfig.colocated_max_trans_m) except rear_far's, beyond it on purpose."""
    from calib.pipeline import RunConfig
    from calib.sim.rig import get_rig

    rig = get_rig(name)
    axis = rig.T_vehicle_cam[:3, 2]
    assert np.degrees(np.arccos(np.clip(axis @ np.array(looks_along, float), -1, 1))) < 10.0
    assert axis[2] <= 0.0  # level or pitched down, never up into the sky
    lever = np.linalg.norm(rig.T_cam_lidar[:3, 3])
    assert lever_m[0] < lever < lever_m[1]
    assert (lever < RunConfig().colocated_max_trans_m) == (name != "rear_far")


def test_a_rolling_shutter_exposes_each_row_at_its_own_instant() -> None:
    """With a 60 ms readout at 15 m/s the top row is the image exposed 30 ms early and the bottom row the one
    exposed 30 ms late (time_offset_ms moves a global shutter's exposure so: its depth images, but where the
    world's moving actors are); the stamps are the middle row's, and a readout of ~0 is the global shutter."""
    rig = small()
    kw = dict(speed_mps=15.0, column_scale=0.5, nthreads=2, keep_depth=True)
    glob = next(simulate_drive(3, 1, rig, **kw))
    rolling = next(simulate_drive(3, 1, rig, readout_ms=60.0, **kw))
    assert rolling.image.stamp_ns == glob.image.stamp_ns
    np.testing.assert_allclose(next(simulate_drive(3, 1, rig, readout_ms=1e-9, **kw)).meta["depth"],
                               glob.meta["depth"], rtol=1e-5)

    def agree(a: np.ndarray, b: np.ndarray) -> float:
        both = np.isfinite(a) & np.isfinite(b)
        return float(np.mean(np.abs(a[both] - b[both]) < 1e-3 * b[both])) if both.sum() > 50 else 0.0

    for row, offset_ms, moved in ((0, -30.0, 0.7), (-1, 30.0, 0.97)):  # (the bottom row is mostly road: the same
        then = next(simulate_drive(3, 1, rig, time_offset_ms=offset_ms, **kw)).meta["depth"]  # wherever the car is)
        assert agree(rolling.meta["depth"][row], then[row]) > 0.99
        assert agree(glob.meta["depth"][row], then[row]) < moved  # the car moved 45 cm


def test_scans_stamped_at_their_sweeps_end() -> None:
    """lidar_stamp="end": the same sweep, its stamp half a sweep later, its points' times half a sweep earlier
    against it (the last firing at 0), the camera's exposure where it was."""
    rig = get_rig("small")
    kw = dict(speed_mps=8.0, column_scale=0.5, nthreads=2)
    forward, end = (next(simulate_drive(3, 1, rig, lidar_stamp=s, **kw)) for s in ("forward", "end"))
    assert end.cloud.stamp_ns - forward.cloud.stamp_ns == 50_000_000 and end.gap_ns == forward.gap_ns - 50_000_000
    assert end.image.stamp_ns == forward.image.stamp_ns
    np.testing.assert_array_equal(end.cloud.xyz, forward.cloud.xyz)
    np.testing.assert_allclose(end.cloud.time_s, forward.cloud.time_s - 0.05, atol=1e-7)
    assert -0.1 <= end.cloud.time_s.min() and end.cloud.time_s.max() <= 0.0
    with pytest.raises(InputError, match="lidar_stamp must be one of"):
        next(simulate_drive(3, 1, rig, lidar_stamp="start", **kw))
