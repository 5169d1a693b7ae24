"""run.rrd written by RerunRecorder, read back with rerun's own RRD reader (never a viewer)."""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.errors import InputError, OutputError
from calib.geometry import se3
from calib.types import CameraModel
from calib.viz import NullRecorder, make_recorder, view_run

ROOT = Path(__file__).resolve().parents[2]
CAMERA = CameraModel(K=[[400.0, 0, 320], [0, 400.0, 240], [0, 0, 1]], D=[-0.2, 0.05, 0.001, -0.001, 0.0],
                     width=640, height=480, distortion_model="plumb_bob")
# LiDAR x forward, z up; camera 10 cm above, looking forward, slightly yawed.
T_CAM_LIDAR = se3.make_T(se3.so3_exp([0.0, 0.02, 0.0]) @ se3.T_OPTICAL_FROM_BODY[:3, :3], [0.0, -0.1, 0.05])


def _scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A wall at x = 20 m and a small box at x = 5 m in front of its centre: the box hides part of the wall."""
    ys, zs = np.meshgrid(np.linspace(-8, 8, 81), np.linspace(-3, 3, 31))
    wall = np.stack([np.full(ys.size, 20.0), ys.ravel(), zs.ravel()], 1)
    by, bz = np.meshgrid(np.linspace(-0.5, 0.5, 21), np.linspace(-0.5, 0.5, 21))
    box = np.stack([np.full(by.size, 5.0), by.ravel(), bz.ravel()], 1)
    xyz = np.concatenate([wall, box])
    intensity = np.concatenate([np.full(len(wall), 10.0), np.full(len(box), 200.0)])
    is_wall = np.r_[np.ones(len(wall), bool), np.zeros(len(box), bool)]
    return xyz, intensity, is_wall


def _read(path: Path) -> dict[str, list]:
    """entity path -> list of (frame or None, record batch) from the RRD's recording store."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = defaultdict(list)
    for chunk in RrdReader(path).stream().to_chunks():
        rb = chunk.to_record_batch()
        frames = rb.column("frame").to_pylist() if "frame" in rb.schema.names else [None] * rb.num_rows
        for i, f in enumerate(frames):
            out[chunk.entity_path].append((f, rb.slice(i, 1)))
    return out


def _points(rb, column: str = "Points2D:positions") -> np.ndarray:
    return np.array(rb.column(column).to_pylist()[0], dtype=np.float64)


@pytest.fixture(scope="module")
def run_rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "run.rrd"
    xyz, intensity, _ = _scene()
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, size=(480, 640, 3), dtype=np.uint8)
    T_init = se3.perturb(T_CAM_LIDAR, [0.05, -0.03, 0.02, 0.2, 0.1, -0.1])
    rec = make_recorder(path)
    rec.log_lidar(xyz, intensity)
    rec.log_camera("/cam/image_raw", CAMERA, T_CAM_LIDAR)
    for i in range(3):
        overlays = {"initial": T_init, "fused": T_CAM_LIDAR, "refined": T_CAM_LIDAR}
        if i != 1:  # frame 1: PnP failed, no per-frame estimate and no correspondences
            overlays["estimate"] = se3.perturb(T_CAM_LIDAR, [0.0, 0.0, 0.001 * i, 0, 0, 0])
        corr = (rng.uniform(0, 640, size=(50, 2)), rng.uniform(0, 1, size=50)) if i != 1 else None
        rec.log_frame(i, "/cam/image_raw", image, CAMERA, xyz, overlays, corr)
        rec.log_frame_scalars(i, 0.1 * i, 0.01 * i, 100 + i, float("nan") if i == 1 else 1.5)
        assert not path.exists()  # atomic: nothing at the final name until close()
    assert rec.close() == path
    return path


def test_file_is_complete_and_atomic(run_rrd):
    assert sorted(p.name for p in run_rrd.parent.iterdir()) == ["run.rrd"]
    from rerun.chunk import RrdReader

    reader = RrdReader(run_rrd)
    assert [r.application_id for r in reader.recordings()] == ["calib"]
    assert reader.blueprints(), "a blueprint must be stored so the file opens with a layout"


def test_entity_tree(run_rrd):
    ents = _read(run_rrd)
    base = "/frames/cam_image_raw/image"
    for e in ["/world/lidar", "/world/lidar/camera", base, f"{base}/initial", f"{base}/estimate", f"{base}/fused",
              f"{base}/refined", f"{base}/correspondences", "/plots/rotation_deviation_deg",
              "/plots/translation_deviation_m", "/plots/inliers", "/plots/rmse_px"]:
        assert e in ents, e
    assert sorted(f for f, _ in ents[base]) == [0, 1, 2]
    lidar = _points(ents["/world/lidar"][0][1], "Points3D:positions")
    assert lidar.shape == (81 * 31 + 21 * 21, 3)
    # the rmse plot skips the failed frame
    assert sorted(f for f, _ in ents["/plots/rmse_px"]) == [0, 2]
    assert [rb.column("Scalars:scalars").to_pylist()[0][0] for f, rb in sorted(ents["/plots/inliers"],
                                                                              key=lambda x: x[0])] == [100, 101, 102]


def test_camera_transform_and_pinhole(run_rrd):
    ents = _read(run_rrd)
    cols = {}
    for _, rb in ents["/world/lidar/camera"]:
        cols.update({n: rb.column(n).to_pylist()[0] for n in rb.schema.names if n.startswith(("Transform3D", "Pinhole"))})
    T_lidar_cam = se3.invert(T_CAM_LIDAR)
    np.testing.assert_allclose(cols["Transform3D:translation"][0], T_lidar_cam[:3, 3], atol=1e-6)
    # rerun stores mat3x3 column-major
    np.testing.assert_allclose(np.array(cols["Transform3D:mat3x3"]).reshape(3, 3).T, T_lidar_cam[:3, :3], atol=1e-6)
    np.testing.assert_allclose(np.array(cols["Pinhole:image_from_camera"]).reshape(3, 3).T, CAMERA.K, atol=1e-6)
    np.testing.assert_allclose(cols["Pinhole:resolution"][0], [640, 480])


def test_overlays_use_opencv_distortion_and_zbuffer(run_rrd):
    ents = _read(run_rrd)
    xyz, _, is_wall = _scene()
    fused = _points(next(rb for f, rb in ents["/frames/cam_image_raw/image/fused"] if f == 0))
    # expected: OpenCV projection with distortion of the points in front of the camera
    xyz_cam = se3.transform_points(T_CAM_LIDAR, xyz)
    rvec, _ = cv2.Rodrigues(np.eye(3))
    uv_cv, _ = cv2.projectPoints(xyz_cam, rvec, np.zeros(3), CAMERA.K, CAMERA.D)
    uv_cv = uv_cv.reshape(-1, 2)
    inside = (uv_cv[:, 0] >= 0) & (uv_cv[:, 0] < 640) & (uv_cv[:, 1] >= 0) & (uv_cv[:, 1] < 480)
    box_uv = uv_cv[inside & ~is_wall]
    # every logged pixel is an OpenCV-projected point (distortion applied; Rerun's Pinhole would not)
    d = np.linalg.norm(fused[:, None, :] - uv_cv[None, inside, :], axis=2).min(axis=1)
    assert d.max() < 1e-3
    # the box is visible; the wall points that project onto the box are culled
    assert np.linalg.norm(fused[:, None] - box_uv[None], axis=2).min(axis=1).__lt__(1e-3).sum() == len(box_uv)
    lo, hi = box_uv.min(0) + 3, box_uv.max(0) - 3
    hidden_wall = inside & is_wall & np.all((uv_cv > lo) & (uv_cv < hi), axis=1)
    assert hidden_wall.sum() > 10
    d_hidden = np.linalg.norm(fused[:, None] - uv_cv[None, hidden_wall], axis=2).min(axis=0)
    assert d_hidden.min() > 1e-3
    # the initial guess is a different overlay with different pixels
    initial = _points(next(rb for f, rb in ents["/frames/cam_image_raw/image/initial"] if f == 0))
    assert np.abs(np.median(initial, 0) - np.median(fused, 0)).max() > 5


def test_missing_overlay_is_cleared_not_left_stale(run_rrd):
    ents = _read(run_rrd)
    est = {f: rb for f, rb in ents["/frames/cam_image_raw/image/estimate"]}
    assert set(est) == {0, 1, 2}
    assert "Points2D:positions" not in est[1].schema.names or est[1].column("Points2D:positions").to_pylist()[0] is None
    corr = {f: rb for f, rb in ents["/frames/cam_image_raw/image/correspondences"]}
    assert _points(corr[0]).shape == (50, 2) and 1 in corr


def test_images_are_jpeg_and_file_small(run_rrd):
    ents = _read(run_rrd)
    _, rb = ents["/frames/cam_image_raw/image"][0]
    assert rb.column("EncodedImage:media_type").to_pylist()[0][0] == "image/jpeg"
    blob = bytes(rb.column("EncodedImage:blob").to_pylist()[0][0])
    assert blob[:2] == b"\xff\xd8"
    assert run_rrd.stat().st_size < 3 * 640 * 480 * 3  # raw RGB of 3 frames would be bigger than the file


def test_overlay_points_are_capped(tmp_path):
    xyz = np.random.default_rng(1).uniform([5, -5, -2], [30, 5, 2], size=(20000, 3))
    path = tmp_path / "cap.rrd"
    with make_recorder(path, max_overlay_points=500) as rec:
        rec.log_frame(0, "cam", np.zeros((480, 640, 3), np.uint8), CAMERA, xyz, {"fused": T_CAM_LIDAR})
    ents = _read(path)
    assert _points(ents["/frames/cam/image/fused"][0][1]).shape == (500, 2)


def test_null_recorder_and_factory_import_no_rerun():
    code = ("import sys, numpy as np\nfrom calib.viz import make_recorder, NullRecorder\n"
            "r = make_recorder(None)\nassert isinstance(r, NullRecorder)\n"
            "r.log_lidar(np.zeros((3, 3)))\nr.log_frame_scalars(0, 1, 1, 1, 1)\nr.close()\n"
            "assert 'rerun' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=60)
    assert NullRecorder().close() is None


def test_view_run_errors_without_rrd_or_display(tmp_path, monkeypatch):
    with pytest.raises(InputError, match="no Rerun recording"):
        view_run(tmp_path)
    (tmp_path / "run.rrd").write_bytes(b"")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform.startswith("linux"):
        with pytest.raises(OutputError, match="no display"):
            view_run(tmp_path)


def test_image_camera_size_mismatch_is_refused(tmp_path):
    with make_recorder(tmp_path / "x.rrd") as rec, pytest.raises(InputError, match="640x480"):
        rec.log_frame(0, "cam", np.zeros((100, 200, 3), np.uint8), CAMERA, np.zeros((5, 3)), {})
    assert (tmp_path / "x.rrd").exists()


def test_log_run_writes_a_whole_camera_run(tmp_path):
    """log_run over the pipeline's own CameraRun: overlays per frame, the final answer as the camera pose."""
    from calib.fuse import FrameEstimate, FusionResult
    from calib.pipeline import CameraRun
    from calib.quality import Verdict
    from calib.refine import RefineResult
    from calib.types import Frame, Image, PointCloud
    from calib.viz.rerun import log_run

    xyz, intensity, _ = _scene()
    T_fused = se3.perturb(T_CAM_LIDAR, [0.002, 0, 0, 0.01, 0, 0])
    frames = [Frame(i, PointCloud(xyz.astype(np.float32), intensity.astype(np.float32), frame_id="velo"),
                    Image(np.full((480, 640, 3), 20 * i, np.uint8), frame_id="cam"), CAMERA) for i in (3, 7, 9)]
    uv = np.array([[100.0, 100.0], [200.0, 220.0]])
    ests = [FrameEstimate(i, se3.perturb(T_CAM_LIDAR, [0.0, 0.01 * k, 0, 0, 0, 0.05 * k]), xyz[:2], uv,
                          np.array([0.9, 0.4]), 40 + k, 1.0 + k, CAMERA) for k, i in enumerate((3, 9))]
    run = CameraRun(camera_topic="/cam/image_raw", lidar_topic="/velo", T_init=se3.T_CAM_LIDAR_FORWARD,
                    prior_given=False, records=[], estimates=ests,
                    fusion=FusionResult(T_fused, [3, 9], {}, T_fused, 1.2, 80),
                    refine=RefineResult(T_CAM_LIDAR, True, "", 1.0, 0.5, 1.0, 0.6),
                    T_final=T_CAM_LIDAR, covariance=np.eye(6) * 1e-6, verdict=Verdict("PASS", []), sync_stats={},
                    all_frames=frames)
    path = log_run(tmp_path / "run.rrd", run, "cam")
    ents = _read(path)
    base = "/frames/cam/image"
    assert sorted(f for f, _ in ents[base]) == [3, 7, 9]
    for name in ("initial", "fused", "refined"):
        assert sorted(f for f, rb in ents[f"{base}/{name}"]) == [3, 7, 9], name
    est = {f: rb for f, rb in ents[f"{base}/estimate"]}
    assert _points(est[3]).size and "Points2D:positions" not in est[7].schema.names  # frame 7: no estimate
    corr = {f: rb for f, rb in ents[f"{base}/correspondences"]}
    np.testing.assert_allclose(_points(corr[9]), uv)
    rot = {f: rb.column("Scalars:scalars").to_pylist()[0][0] for f, rb in ents["/plots/rotation_deviation_deg"]}
    assert set(rot) == {3, 9} and rot[3] == pytest.approx(0.0, abs=1e-6)
    assert rot[9] == pytest.approx(np.degrees(0.01), rel=1e-4)
    cols = {n: rb.column(n).to_pylist()[0] for _, rb in ents["/world/lidar/camera"] for n in rb.schema.names}
    np.testing.assert_allclose(cols["Transform3D:translation"][0], se3.invert(T_CAM_LIDAR)[:3, 3], atol=1e-6)
    assert f"{base}/intensity_check" not in ents  # no bias check ran


def _checked_run(**checks):
    """(scan xyz, a WARN CameraRun of two frames at T_CAM_LIDAR with no network answer) carrying ``checks``
    (intensity_check=..., basin=...): what log_run draws beside the answer."""
    from calib.pipeline import CameraRun
    from calib.quality import Verdict
    from calib.types import Frame, Image, PointCloud

    xyz, intensity, _ = _scene()
    frames = [Frame(i, PointCloud(xyz.astype(np.float32), intensity.astype(np.float32), frame_id="velo"),
                    Image(np.full((480, 640, 3), 40, np.uint8), frame_id="cam"), CAMERA) for i in (1, 2)]
    return xyz, CameraRun(camera_topic="/cam/image_raw", lidar_topic="/velo", T_init=None, prior_given=False,
                          records=[], estimates=[], fusion=None, refine=None, T_final=T_CAM_LIDAR,
                          covariance=np.eye(6) * 1e-6, verdict=Verdict("WARN", []), sync_stats={}, all_frames=frames,
                          **checks)


def test_log_run_shows_the_bias_check_optimum_where_it_warned(tmp_path):
    """Where NID disagreed with the answer, run.rrd carries its optimum as an overlay to compare by eye."""
    from calib.intensity_check import IntensityCheck
    from calib.viz.rerun import log_run, visible_projection

    delta = np.array([0.0, 0.0, np.deg2rad(0.8), 0.0, 0.15, 0.0])  # 0.8 deg about the optical axis, 15 cm down
    xyz, run = _checked_run(intensity_check=IntensityCheck(delta, 0.8, 0.15, False, 5000, warned=True))
    ents = _read(log_run(tmp_path / "run.rrd", run, "cam"))
    shown = {f: _points(rb) for f, rb in ents["/frames/cam/image/intensity_check"]}
    assert sorted(shown) == [1, 2] and len(shown[1]) > 100
    uv, _ = visible_projection(se3.perturb(T_CAM_LIDAR, delta), xyz, CAMERA)  # where NID's pose puts the points
    nearest = np.linalg.norm(shown[1][:5, None, :] - uv[None, :, :], axis=2).min(axis=1)
    assert nearest.max() < 1e-3, nearest  # each logged point is one of that projection's (float32)


def test_log_run_shows_the_optimum_image_edges_fit_as_well_as_the_answer(tmp_path):
    """Where the basin check found another optimum the frames cannot tell from the answer, run.rrd draws it."""
    from calib.basin_check import BasinCheck
    from calib.viz.rerun import log_run, visible_projection

    T_other = se3.perturb(T_CAM_LIDAR, [np.deg2rad(0.6), 0.0, 0.0, 0.0, 0.17, 0.0])  # tilted, 17 cm lower
    xyz, run = _checked_run(basin=BasinCheck(4, se3.delta_between(T_CAM_LIDAR, T_other), lead_sigmas=0.5, ties=2,
                                             compared=4, frames=16, T_other=T_other))
    ents = _read(log_run(tmp_path / "run.rrd", run, "cam"))
    shown = {f: _points(rb) for f, rb in ents["/frames/cam/image/basin_check"]}
    assert sorted(shown) == [1, 2] and len(shown[1]) > 100
    uv, _ = visible_projection(T_other, xyz, CAMERA)
    nearest = np.linalg.norm(shown[1][:5, None, :] - uv[None, :, :], axis=2).min(axis=1)
    assert nearest.max() < 1e-3, nearest
    run.basin = BasinCheck(4)  # the check ran and found none: nothing to draw
    assert "/frames/cam/image/basin_check" not in _read(log_run(tmp_path / "none.rrd", run, "cam"))


@pytest.mark.parametrize("model", ["none", "equidistant", "plumb_bob"])
def test_overlay_projection_is_project_lidar_with_its_occlusion(model):
    """The overlays' compiled projection (undistorted and fisheye cameras) keeps the points project_lidar
    keeps, at the same pixels; plumb_bob goes through project_lidar itself (its fold-back guard)."""
    from calib.geometry.camera import project_lidar
    from calib.geometry.visibility import zbuffer_visible
    from calib.viz.rerun import visible_projection

    D = {"none": np.zeros(5), "equidistant": np.array([0.05, -0.01, 0.003, -0.001]),
         "plumb_bob": np.array([-0.2, 0.05, 1e-3, -1e-3, 0.0])}[model]
    camera = CameraModel(CAMERA.K, D, CAMERA.width, CAMERA.height, model if model != "none" else "plumb_bob")
    rng = np.random.default_rng(2)
    xyz = np.c_[rng.uniform(-20, 40, 20000), rng.uniform(-20, 20, 20000), rng.uniform(-2, 3, 20000)]
    uv, depth = visible_projection(T_CAM_LIDAR, xyz, camera)
    ref_uv, ref_depth, inside = project_lidar(T_CAM_LIDAR, xyz, camera)
    keep = zbuffer_visible(ref_uv[inside], ref_depth[inside], camera.width, camera.height)
    assert len(uv) > 500 and len(uv) == int(keep.sum())
    np.testing.assert_allclose(uv, ref_uv[inside][keep], atol=1e-7)
    np.testing.assert_allclose(depth, ref_depth[inside][keep], atol=1e-9)
