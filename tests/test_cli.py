"""The real CLI in a subprocess: one clear line and a non-zero exit on bad input, JSON for scripts."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_logs" / "synthetic_drive.mcap"


def calib(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "calib.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_topics_json_names_the_pair_it_would_use():
    res = calib("topics", str(SAMPLE), "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    text = json.dumps(summary)
    assert "/camera/image_raw" in text and "/lidar/points" in text


@pytest.mark.parametrize(
    "args, needle",
    [
        (["run", "missing.mcap"], "no such log"),
        (["topics", "missing.mcap"], "missing.mcap"),
        (["run", str(SAMPLE), "--init", "1 2 3"], "x y z roll pitch yaw"),
        (["run", str(SAMPLE), "--init", "nothere.yaml"], "no such file"),
        (["run", str(SAMPLE), "--camera-latency-ms", "5000"], "--camera-latency-ms 5000"),
        (["export", "nothere.yaml", "--format", "urdf"], "nothere.yaml"),
    ],
)
def test_bad_input_is_one_line_and_nonzero(args, needle, tmp_path):
    res = calib(*args, "--out", str(tmp_path / "o")) if args[0] == "run" else calib(*args)
    assert res.returncode == 1
    lines = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("calib: error:") and needle in lines[0], res.stderr
    assert not (tmp_path / "o" / "calibration.yaml").exists()


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    res = calib("run", str(SAMPLE), "--out", str(blocker / "sub"))
    assert res.returncode == 1 and "writable" in res.stderr, res.stderr


def test_debug_shows_the_traceback():
    res = calib("--debug", "run", "missing.mcap")
    assert res.returncode == 1 and "Traceback" in res.stderr


def test_run_writes_its_outputs_and_prints_the_summary(tmp_path):
    """`calib run` itself, from launch to exit, with the shipped weights (6 of the sample log's frames), given
    a camera latency: recorded in config.yaml and calibration.yaml, said in report.md."""
    out = tmp_path / "out"
    res = calib("run", str(SAMPLE), "--max-frames", "6", "--no-rerun", "--out", str(out), "--camera-latency-ms", "3")
    assert res.returncode in (0, 2), res.stderr
    assert "internal error" not in res.stderr and "calib run synthetic_drive.mcap" in res.stderr, res.stderr
    for name in ("calibration.yaml", "frames.csv", "report.md", "config.yaml"):
        assert (out / name).stat().st_size > 0, name
    assert yaml.safe_load((out / "config.yaml").read_text())["pipeline"]["camera_latency_ms"] == 3.0
    assert yaml.safe_load((out / "calibration.yaml").read_text())["method"]["config"]["camera_latency_ms"] == 3.0
    report = (out / "report.md").read_text()
    assert "scans deskewed 3.0 ms before each image's stamp" in report
    assert "the camera's latency was not measured" in report  # the sample log keeps one speed


def test_the_summary_says_why_a_second_start_passed(tmp_path, monkeypatch, capsys):
    """A PASS whose answer the network did not give prints what confirmed it (quality.confirm_second_start);
    the run is real, its verdict set to such a PASS on the way out of run_camera."""
    import calib.runner as runner
    from calib.pipeline import run_camera

    def confirmed(*args, **kwargs):
        run = run_camera(*args, **kwargs)
        run.verdict.verdict, run.verdict.reasons = "PASS", []
        run.verdict.confirmation = "NID and the direction of travel agree"
        return run

    monkeypatch.setattr(runner, "run_camera", confirmed)
    code = runner.run_from_cli(str(SAMPLE), None, None, None, None, 4, None, "cpu", str(tmp_path / "o"), False,
                               False, None, False)
    err = capsys.readouterr().err
    assert code == 0 and "PASS: NID and the direction of travel agree" in err, err


@pytest.fixture(scope="module")
def two_camera_log(tmp_path_factory):
    """A small synthetic drive written again with a second camera beside the first: the same camera model
    and stamps (+1 ms), but every image one flat grey, which no frame passes the texture gate with."""
    from dataclasses import replace

    import numpy as np

    from calib.io import iter_frames
    from calib.io.write import write_log
    from calib.sim.writers import make_log

    folder = tmp_path_factory.mktemp("two_cameras")
    one = make_log(folder / "one.mcap", seed=1, frames=8, camera="small", image_encoding="jpeg")["log"]
    frames = []
    for f in iter_frames(str(one)):
        frames.append(replace(f, camera_topic="/cam_a/image", lidar_topic="/lidar/points"))
        flat = replace(f.image, pixels=np.full_like(f.image.pixels, 128), stamp_ns=f.image.stamp_ns + 1_000_000,
                       frame_id="cam_b_optical")
        frames.append(replace(f, image=flat, camera_topic="/cam_b/image", lidar_topic="/lidar/points"))
    return write_log(folder / "two.mcap", frames, "mcap-ros2", image_encoding="jpeg")


def test_camera_all_calibrates_each_camera_and_names_one_that_cannot_be(two_camera_log, tmp_path):
    out = tmp_path / "out"
    res = calib("run", str(two_camera_log), "--camera", "all", "--max-frames", "6", "--no-rerun", "--out", str(out))
    # one camera calibrated (its folder, its row in the summary), the other named with why: exit 1, or 2 where
    # the calibrated one's verdict is a FAIL (on this 6-frame, 320 x 240 drive it is: 1-sigma 0.53 deg / 26 cm)
    import yaml

    assert (out / "cam_a" / "calibration.yaml").exists() and not (out / "cam_b").exists()
    verdict = yaml.safe_load((out / "cam_a" / "calibration.yaml").read_text())["quality"]["verdict"]
    assert res.returncode == (2 if verdict == "FAIL" else 1), res.stderr
    assert "/cam_b/image: no calibration: no frames left after selection" in res.stderr, res.stderr
    assert "no calibration for /cam_b/image" in res.stderr and "/cam_a/image" in res.stderr


def test_sim_then_run_from_tf_static_with_a_config_then_export(tmp_path):
    """The commands one after another, as a user would: `calib sim --tf` writes a drive whose /tf_static holds
    the true mounts; `calib run --init tf --config` takes its prior from there and its settings from a YAML
    (the summary says how far the answer is from the prior; config.yaml records the settings); `calib export`
    writes the answer for a vehicle stack."""
    import yaml

    log = tmp_path / "tf.mcap"
    res = calib("sim", str(log), "--seed", "2", "--frames", "6", "--rig", "small", "--tf")
    assert res.returncode == 0 and log.exists() and log.with_suffix("").with_suffix(".gt.yaml").exists(), res.stderr
    (tmp_path / "settings.yaml").write_text("bootstrap: 5\nrefine_max_rot_deg: 2.0\n")
    out = tmp_path / "out"
    res = calib("run", str(log), "--init", "tf", "--config", str(tmp_path / "settings.yaml"), "--no-rerun",
                "--out", str(out))
    assert res.returncode in (0, 2), res.stderr
    assert "from the --init prior" in res.stderr, res.stderr
    resolved = yaml.safe_load((out / "config.yaml").read_text())["pipeline"]
    assert resolved["bootstrap"] == 5 and resolved["refine_max_rot_deg"] == 2.0
    urdf = calib("export", str(out / "calibration.yaml"), "--format", "urdf")
    assert urdf.returncode == 0 and "<joint" in urdf.stdout, urdf.stderr
    res = calib("export", str(out / "calibration.yaml"), "--format", "kitti", "-o", str(tmp_path / "calib.txt"))
    assert res.returncode == 0 and "Tr_velo_to_cam" in (tmp_path / "calib.txt").read_text(), res.stderr
