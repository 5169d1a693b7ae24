"""Weights registry: name -> file (in calib/model/weights/), version, sha256, config.

Loading checks the sha256 and loads ``strict=True`` on CPU first (style.md 11). A local path overrides.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

WEIGHTS_DIR = Path(__file__).parent / "weights"
DEFAULT_WEIGHTS = "crossi2p-cpu-v2"

REGISTRY: dict[str, dict] = {
    # trained by the commands in docs/network.md; sha256 of the shipped file. v2 (default) = v1 + 1200 mix
    # steps + 2 x 2275 calib-prior steps at lr 3e-4; v1 is kept: Table 3 starts from it
    "crossi2p-cpu-v2": {"file": "crossi2p-cpu-v2.pt", "version": 2, "config": "cpu", "sha256": "be8a17dad4901704b087e215f10a87389a2fc96fc8feb43dc5c04461c61ed762"},
    "crossi2p-cpu-v1": {"file": "crossi2p-cpu-v1.pt", "version": 1, "config": "cpu", "sha256": "15fb6a97b51dd4a5851eb9bdb3d5a39a99261a7de112cbfc8c645c8d1d22ddc2"},
}


def sha256_of(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
