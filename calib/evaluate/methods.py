"""The methods a table compares. Every method has one interface:

``estimate(image, camera, xyz_prior, intensity) -> Matches | PnPResult``

image: (H, W, 3) uint8 RGB; camera: its CameraModel; xyz_prior: (N, 3) the cloud in the *prior camera frame*
(``transform_points(T_init, xyz_lidar)``, docs/internal_api.md); intensity: (N,) or None. A method returns
either 2D-3D matches (the harness runs the same robust PnP for all of them and scores the matches too) or a
pose it solved itself (``PnPResult.T_cam_lidar`` is then T_cam_prior). Methods never see the truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from calib.errors import InputError, WeightsError
from calib.geometry.pnp import PnPResult
from calib.types import CameraModel


@dataclass
class Matches:
    """2D-3D matches, field for field the network's ``Correspondences`` (calib/model/api.py).

    xyz: (M, 3) points of the cloud passed in (prior frame); uv: (M, 2) pixels of the original image;
    weight: (M,) confidence in [0, 1].
    """

    xyz: np.ndarray
    uv: np.ndarray
    weight: np.ndarray


class Method(Protocol):
    name: str

    def estimate(self, image: np.ndarray, camera: CameraModel, xyz_prior: np.ndarray,
                 intensity: np.ndarray | None) -> Matches | PnPResult: ...


class NetworkMethod:
    """Our network (calib.model.api.load_estimator), imported lazily so the classical rows need no torch."""

    def __init__(self, weights: str | None = None, name: str = "CrossI2P (ours)", device: str = "cpu") -> None:
        try:
            from calib.model.api import load_estimator
        except ImportError as err:
            raise WeightsError(f"the network is not available in this checkout ({err}); evaluate the "
                               "classical baseline alone with --methods sift") from err
        self.name = name
        self.weights = weights
        self._est = load_estimator(weights, device=device)

    def estimate(self, image: np.ndarray, camera: CameraModel, xyz_prior: np.ndarray,
                 intensity: np.ndarray | None) -> Matches:
        c = self._est.correspondences(image, camera, xyz_prior, intensity)
        return Matches(np.asarray(c.xyz, np.float64), np.asarray(c.uv, np.float64), np.asarray(c.weight, np.float64))


def parse_weights(weights: str | None) -> list[tuple[str, str | None]]:
    """``W`` -> [("CrossI2P (ours)", W)]; ``name=path,name2=path2`` -> named rows (Table 3); None -> default."""
    if not weights:
        return [("CrossI2P (ours)", None)]
    out = []
    for part in weights.split(","):
        name, eq, path = part.partition("=")
        if not eq:
            if len(weights.split(",")) > 1:
                raise InputError(f"--weights {weights!r}: name every file when giving several (name=path,...)")
            return [("CrossI2P (ours)", part.strip())]
        if not name.strip() or not path.strip():
            raise InputError(f"--weights entry {part!r}: use name=path")
        out.append((name.strip(), path.strip()))
    return out


def build_methods(methods: list | None, weights: str | None) -> list:
    """Method objects from names (``network``, ``sift``) or objects; the network gives one row per weights."""
    from calib.evaluate.classical import SiftPnP

    out = []
    for m in methods if methods is not None else ["network", "sift"]:
        if not isinstance(m, str):
            out.append(m)
        elif m == "network":
            out.extend(NetworkMethod(path, name) for name, path in parse_weights(weights))
        elif m == "sift":
            out.append(SiftPnP())
        else:
            raise InputError(f"unknown method {m!r}: use network or sift")
    names = [m.name for m in out]
    if len(set(names)) != len(names):
        raise InputError(f"two methods share a name ({names}): name the weights differently")
    return out
