"""The dependency direction of design.md, checked on the source (an import-linter contract as a test)."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "calib"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _files(*parts: str):
    for part in parts:
        p = ROOT / part
        yield from ([p] if p.suffix == ".py" else sorted(p.rglob("*.py")))


def _violations(files, forbidden: tuple[str, ...]):
    out = []
    for f in files:
        for name in _imports(f):
            if any(name == x or name.startswith(x + ".") for x in forbidden):
                out.append(f"{f.relative_to(ROOT.parent)} imports {name}")
    return out


def test_io_export_fuse_are_torch_free():
    files = [*_files("io", "export", "fuse.py", "select.py", "quality.py", "prior.py")]
    assert not _violations(files, ("torch", "calib.model", "calib.train"))


def test_model_never_imports_io_viz_export_pipeline_train():
    forbidden = ("calib.io", "calib.viz", "calib.export", "calib.pipeline", "calib.train", "calib.runner", "calib.cli")
    assert not _violations(_files("model"), forbidden)


def test_only_viz_imports_rerun():
    files = [f for f in ROOT.rglob("*.py") if "viz" not in f.parts]
    assert not _violations(files, ("rerun",))


def test_open3d_only_through_the_libusb_loader():
    files = [f for f in ROOT.rglob("*.py") if f.name != "_open3d.py"]
    assert not _violations(files, ("open3d",))


def test_geometry_depends_on_nothing_above_it():
    forbidden = ("calib.io", "calib.model", "calib.train", "calib.sim", "calib.pipeline", "calib.viz", "calib.export")
    assert not _violations(_files("geometry"), forbidden)


def test_cli_help_and_export_stay_light():
    code = (
        "import sys, calib.cli; from calib.export import export_calibration; "
        "heavy = [m for m in ('torch', 'open3d', 'rerun') if m in sys.modules]; print(heavy); sys.exit(bool(heavy))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_open3d_loads_without_its_plotly_viewer_until_it_is_used():
    """calib._open3d defers open3d's plotly viewer (dash, plotly: half of open3d's import in every worker);
    the viewer still works on first use, from the real module."""
    code = (
        "import sys, numpy as np; from calib._open3d import open3d; o3d = open3d(); "
        "assert 'dash' not in sys.modules and 'plotly' not in sys.modules, 'viewer loaded with open3d'; "
        "pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.random.default_rng(0).random((50, 3)))); "
        "fig = o3d.visualization.get_plotly_fig([pc]); "
        "assert type(fig).__name__ == 'Figure' and 'dash' in sys.modules; "
        "assert sys.modules['open3d.visualization.draw_plotly'].__file__.endswith('draw_plotly.py'); "
        "assert o3d.visualization.draw_plotly is sys.modules['open3d.visualization.draw_plotly'].draw_plotly"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
