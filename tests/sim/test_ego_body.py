"""The ego vehicle's body in view (calib.sim.ego_body): where the rig says, rigid with the camera, hiding the street."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError
from calib.geometry.camera import project_lidar
from calib.sim.ego_body import COVER
from calib.sim.rig import get_rig
from calib.sim.sequence import simulate_drive


def _small_kitti():
    """kitti_like at a quarter of its width and height (the same view, 16x fewer rays)."""
    rig = get_rig("kitti_like")
    K = rig.camera.K.copy()
    K[:2] /= 4
    from dataclasses import replace

    return replace(rig, camera=replace(rig.camera, K=K, width=310, height=94))


@pytest.fixture(scope="module")
def drives():
    rig = _small_kitti()
    kw = dict(keep_depth=True, column_scale=0.25, nthreads=2, speed_mps=10.0)
    plain = list(simulate_drive(13, 3, rig, **kw))
    hood = list(simulate_drive(13, 3, rig, ego_body="hood", **kw))
    rolling = [list(simulate_drive(13, 2, rig, ego_body=body, readout_ms=30.0, **kw)) for body in ("none", "hood")]
    return rig, plain, hood, rolling


def test_body_covers_the_bottom_rows_and_stays_put(drives) -> None:
    rig, plain, hood, rolling = drives
    body = [f.meta["depth"] < g.meta["depth"] for f, g in zip(hood, plain)]  # the body: nearer than the street
    centre = body[0][:, rig.camera.width // 2]
    assert abs(centre.sum() / rig.camera.height - COVER) < 0.03  # at the centre column, COVER of the rows
    assert centre[-int(COVER * rig.camera.height) + 2:].all() and not centre[: rig.camera.height // 2].any()
    assert 0.5 < body[0][-1].mean() < 0.8  # the bottom row: a 1.8 m bonnet 2 m ahead under an 81 deg view
    rows = [f.meta["depth"] < g.meta["depth"] for f, g in zip(rolling[1], rolling[0])]
    assert all((b == body[0]).all() for b in body[1:] + rows)  # rigid with the camera, under a rolling shutter too
    # where it is not, the street is rendered as without it: the same depth, to the last bit
    for f, g, b in zip(hood, plain, body):
        assert np.array_equal(f.meta["depth"][~b], g.meta["depth"][~b])
        assert np.array_equal(f.cloud.xyz, g.cloud.xyz)  # the LiDAR does not see it
    # the body hides street points the LiDAR measures: they project onto it, beyond its depth
    uv, z, ok = project_lidar(hood[0].T_cam_lidar_gt, hood[0].cloud.xyz, rig.camera)
    px = np.round(uv[ok]).astype(int).clip(0, [rig.camera.width - 1, rig.camera.height - 1])
    hidden = body[0][px[:, 1], px[:, 0]]
    assert hidden.sum() > 50 and (z[ok][hidden] > hood[0].meta["depth"][px[hidden, 1], px[hidden, 0]]).all()


def test_unknown_body_is_refused() -> None:
    with pytest.raises(InputError, match="ego_body must be one of none, hood"):
        next(simulate_drive(1, 1, _small_kitti(), ego_body="roof"))
