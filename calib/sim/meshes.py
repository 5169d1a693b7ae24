"""Triangle-soup builder with per-triangle material, tint and reflectivity (the world's only mesh type).

Frames: world x east, y north, z up, metres. Primitives are built in a local frame and placed with a yaw
about z (every object in a street stands upright) plus a translation.
"""

from __future__ import annotations

import numpy as np

from calib.sim.materials import MATERIAL_ID, MATERIALS

_BOX_V = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=np.float64) - 0.5
# outward-facing (counter-clockwise seen from outside) triangles of the unit cube
_BOX_T = np.array(
    [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
     [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]], dtype=np.int64)


def _sphere(n_lat: int = 6, n_lon: int = 10) -> tuple[np.ndarray, np.ndarray]:
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    v = [[0, 0, 1]] + [[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)] for a in lat for b in lon] + [[0, 0, -1]]
    t = [[0, 1 + j, 1 + (j + 1) % n_lon] for j in range(n_lon)]
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + (j + 1) % n_lon
            t += [[a, a + n_lon, b], [b, a + n_lon, b + n_lon]]
    last = len(v) - 1
    t += [[last, 1 + (n_lat - 2) * n_lon + (j + 1) % n_lon, 1 + (n_lat - 2) * n_lon + j] for j in range(n_lon)]
    return np.array(v, dtype=np.float64), np.array(t, dtype=np.int64)


def _cylinder(n: int) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    v = np.concatenate([np.c_[ring, np.zeros(n)], np.c_[ring, np.ones(n)], [[0, 0, 0], [0, 0, 1]]])
    t = []
    for j in range(n):
        k = (j + 1) % n
        t += [[j, k, n + j], [k, n + k, n + j], [2 * n, k, j], [2 * n + 1, n + j, n + k]]
    return v, np.array(t, dtype=np.int64)


_SPHERE = _sphere()
_CYL = {n: _cylinder(n) for n in (6, 8, 12)}


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class MeshBuilder:
    """Accumulates triangles; ``arrays()`` returns (vertices (V,3) f32, triangles (T,3) u32, material (T,),
    tint (T,3) f32, reflectivity (T,) f32)."""

    def __init__(self) -> None:
        self._v: list[np.ndarray] = []
        self._t: list[np.ndarray] = []
        self._m: list[np.ndarray] = []
        self._c: list[np.ndarray] = []
        self._r: list[np.ndarray] = []

    def add(self, v: np.ndarray, t: np.ndarray, material: str, tint=None, refl: float | None = None) -> None:
        mid = MATERIAL_ID[material]
        mat = MATERIALS[mid]
        self._v.append(v)
        self._t.append(t)  # local indices; offsets are applied in arrays()
        n = len(t)
        self._m.append(np.full(n, mid, np.int32))
        self._c.append(np.tile(np.asarray(mat.tint if tint is None else tint, np.float32), (n, 1)))
        self._r.append(np.full(n, mat.reflectivity if refl is None else refl, np.float32))

    def box(self, center, size, material: str, yaw: float = 0.0, tint=None, refl=None, R=None,
            top_scale: tuple[float, float] | None = None, top_shift: float = 0.0) -> None:
        """Box of ``size`` (sx, sy, sz) centred at ``center``; rotated by ``R`` or by ``yaw`` about z.

        ``top_scale`` shrinks the top face (a frustum: car cabins, roofs), ``top_shift`` moves it along x."""
        R = rot_z(yaw) if R is None else R
        v0 = _BOX_V.copy()
        if top_scale is not None:
            top = v0[:, 2] > 0
            v0[top, 0] = v0[top, 0] * top_scale[0] + top_shift
            v0[top, 1] *= top_scale[1]
        v = (v0 * np.asarray(size, float)) @ R.T + np.asarray(center, float)
        self.add(v, _BOX_T, material, tint, refl)

    def cylinder(self, base, radius: float, height: float, material: str, n: int = 8, tint=None, refl=None,
                 R=None) -> None:
        """Cylinder standing on ``base`` (axis +z of ``R``, default world up)."""
        v0, t = _CYL[n]
        v = v0 * np.array([radius, radius, height])
        if R is not None:
            v = v @ R.T
        self.add(v + np.asarray(base, float), t, material, tint, refl)

    def ellipsoid(self, center, radii, material: str, rng: np.random.Generator | None = None, bumps: float = 0.0,
                  tint=None, refl=None) -> None:
        """Ellipsoid; ``bumps`` > 0 jitters the radius per vertex (lumpy tree canopies and bushes)."""
        v0, t = _SPHERE
        scale = np.ones((len(v0), 1))
        if rng is not None and bumps > 0:
            scale = 1.0 + bumps * (rng.random((len(v0), 1)) - 0.5)
        self.add(v0 * scale * np.asarray(radii, float) + np.asarray(center, float), t, material, tint, refl)

    def extend(self, other: MeshBuilder, R: np.ndarray | None = None, t: np.ndarray | None = None) -> None:
        """Append another builder's triangles, optionally moved by (R, t)."""
        for v, tri, m, c, r in zip(other._v, other._t, other._m, other._c, other._r):
            v2 = v if R is None else v @ R.T
            v2 = v2 if t is None else v2 + t
            self._v.append(v2)
            self._t.append(tri)
            self._m.append(m)
            self._c.append(c)
            self._r.append(r)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not self._v:
            z = np.zeros((0, 3))
            return z.astype(np.float32), z.astype(np.uint32), np.zeros(0, np.int32), z.astype(np.float32), np.zeros(0, np.float32)
        offsets = np.cumsum([0] + [len(v) for v in self._v[:-1]])
        tris = np.concatenate([t + o for t, o in zip(self._t, offsets)])
        return (np.concatenate(self._v).astype(np.float32), tris.astype(np.uint32),
                np.concatenate(self._m), np.concatenate(self._c), np.concatenate(self._r))
