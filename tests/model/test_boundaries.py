"""Dependency direction (design.md): model never imports io/viz/export/pipeline/train; protocols are torch-free."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = ("calib.io", "calib.viz", "calib.export", "calib.pipeline", "calib.train", "calib.evaluate")


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_model_imports_stay_inside():
    bad = {(p.name, m) for p in (ROOT / "calib" / "model").glob("*.py") for m in _imports(p)
           if m.startswith(FORBIDDEN) or m == "rerun" or m == "open3d"}
    assert not bad


def test_protocols_do_not_import_torch():
    code = "import sys; import calib.train.protocols; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
