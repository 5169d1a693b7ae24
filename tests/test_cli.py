"""The real CLI in a subprocess: one clear line and a non-zero exit on bad input, JSON for scripts."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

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
