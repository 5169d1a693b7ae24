"""Materials of the synthetic world: procedural albedo textures and LiDAR reflectivity.

Every triangle carries a material id (index into ``MATERIALS``), an RGB tint and a reflectivity factor.
Textures are evaluated at the 3D hit point (triplanar: walls use (along-wall, up), floors use (x, y);
see plane_coords), so meshes need no UVs. A pattern returns a (N,) luminance modulation in about
[0, 1.25]; ``albedo`` multiplies it by the tint. LiDAR intensity is ``reflectivity * falloff(incidence)``
(see calib.sim.lidar), with reflectivity in [0, 1] like KITTI's calibrated intensity.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


def _hash3(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray) -> np.ndarray:
    """Integer lattice -> pseudo-random value in [0, 1) (a cheap integer hash, vectorized)."""
    h = (ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFF).astype(np.float64) / 65536.0


_TABLE_N = 256
_TABLE = np.random.default_rng(20261214).random((_TABLE_N, _TABLE_N)).astype(np.float32)  # fixed: textures never change
# wrapped by one row and column so the +1 neighbours need no modulo; flat for cheap 1-D gathers
_FLAT = np.pad(_TABLE, ((0, 1), (0, 1)), mode="wrap").ravel()
_ROW = _TABLE_N + 1


def noise2(s: np.ndarray, t: np.ndarray, scale: float) -> np.ndarray:
    """Bilinear value noise in [0, 1) over surface coordinates (s, t) in metres, feature size 1/scale m.

    A periodic 256x256 lattice table (period 256/scale m) instead of a hash: four gathers per point."""
    qs, qt = s * np.float32(scale), t * np.float32(scale)
    i0, j0 = np.floor(qs), np.floor(qt)
    fs, ft = qs - i0, qt - j0
    fs, ft = fs * fs * (3 - 2 * fs), ft * ft * (3 - 2 * ft)  # smoothstep hides the lattice
    k = (i0.astype(np.int32) & (_TABLE_N - 1)) * _ROW + (j0.astype(np.int32) & (_TABLE_N - 1))
    a00, a10 = _FLAT[k], _FLAT[k + _ROW]
    a01, a11 = _FLAT[k + 1], _FLAT[k + _ROW + 1]
    a = a00 + fs * (a10 - a00)
    b = a01 + fs * (a11 - a01)
    return a + ft * (b - a)


def fbm2(s: np.ndarray, t: np.ndarray, scale: float, octaves: int = 2) -> np.ndarray:
    """Fractal noise in about [0, 1): ``octaves`` octaves of noise2, each twice as fine."""
    out, amp, tot = np.zeros(len(s), np.float32), 1.0, 0.0
    for o in range(octaves):
        out += amp * noise2(s + 17.3 * o, t - 9.1 * o, scale * 2**o)
        tot += amp
        amp *= 0.5
    return out / tot


def plane_coords(p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triplanar (s, t) coordinates: horizontal along the surface and up (z) for walls, (x, y) for floors."""
    vertical = np.abs(n[:, 2]) < 0.7
    # along-wall coordinate: project onto the horizontal tangent (-n_y, n_x)
    nh = np.sqrt(n[:, 0] ** 2 + n[:, 1] ** 2) + 1e-9
    s_wall = (-p[:, 0] * n[:, 1] + p[:, 1] * n[:, 0]) / nh
    s = np.where(vertical, s_wall, p[:, 0])
    t = np.where(vertical, p[:, 2], p[:, 1])
    return s, t


def _asphalt(s, t):
    return 0.55 + 0.6 * fbm2(s, t, 1.5) + 0.6 * (noise2(s, t, 45.0) - 0.5) + 0.3 * (noise2(s, t, 9.0) - 0.5)


def _paint(s, t):
    return 0.95 + 0.1 * noise2(s, t, 20.0)


def _concrete(s, t):
    return 0.8 + 0.3 * fbm2(s, t, 3.0) + 0.15 * (noise2(s, t, 30.0) - 0.5)


def _paving(s, t):
    grout = (np.abs(np.mod(s, 0.4) - 0.2) > 0.19) | (np.abs(np.mod(t, 0.4) - 0.2) > 0.19)
    return np.where(grout, 0.55, 0.85 + 0.2 * noise2(s, t, 2.5))


def _brick(s, t):
    row = np.floor(t / 0.075)
    s = s + 0.12 * (row % 2)  # running bond: every other course shifted by half a brick
    mortar = (np.mod(t, 0.075) < 0.012) | (np.mod(s, 0.24) < 0.012)
    brick = 0.8 + 0.35 * _hash3(np.floor(s / 0.24).astype(np.int64), row.astype(np.int64), np.zeros_like(row, np.int64))
    return np.where(mortar, 1.25, brick)


def _plaster(s, t):
    return 0.85 + 0.2 * fbm2(s, t, 1.5) + 0.25 * (noise2(s, t, 30.0) - 0.5)


def _glass(s, t):
    return 0.6 + 0.5 * noise2(s, t, 0.7)  # reflections of the street, faked as slow noise


def _wood(s, t):
    return 0.8 + 0.25 * np.sin(40.0 * s + 6.0 * noise2(s, t, 3.0)) ** 2


def _metal(s, t):
    return 0.9 + 0.1 * noise2(s, t, 5.0)


def _sign(s, t):
    return np.where((np.mod(s, 0.5) < 0.25) ^ (np.mod(t, 0.5) < 0.25), 1.0, 0.7)


def _bark(s, t):
    return 0.55 + 0.7 * noise2(s * 8.0, t, 3.0)


def _foliage(s, t):
    leaves = noise2(s, t, 14.0) * noise2(s + 3.1, t, 31.0)
    return 0.2 + 0.5 * fbm2(s, t, 2.0) + 2.2 * leaves * leaves


def _grass(s, t):
    return 0.5 + 0.6 * fbm2(s, t, 0.8, 2) + 0.7 * (noise2(s, t, 25.0) - 0.5)


def _flat(s, t):
    return np.ones(len(s), np.float32)


def _roof(s, t):
    return 0.8 + 0.2 * (np.mod(t, 0.3) < 0.03) + 0.1 * noise2(s, t, 4.0)


@dataclass(frozen=True)
class Material:
    """A surface kind: ``pattern(s (N,), t (N,)) -> (N,)`` luminance over the surface coordinates (m, see
    plane_coords), default RGB tint, LiDAR reflectivity."""

    name: str
    pattern: Callable[[np.ndarray, np.ndarray], np.ndarray]
    tint: tuple[float, float, float]
    reflectivity: float


MATERIALS: tuple[Material, ...] = (
    Material("asphalt", _asphalt, (0.16, 0.16, 0.17), 0.42),
    Material("lane_paint", _paint, (0.85, 0.85, 0.8), 0.85),  # retroreflective beads: bright in LiDAR
    Material("concrete", _concrete, (0.5, 0.49, 0.46), 0.45),
    Material("paving", _paving, (0.45, 0.42, 0.4), 0.42),
    Material("brick", _brick, (0.55, 0.27, 0.18), 0.38),
    Material("plaster", _plaster, (0.75, 0.7, 0.6), 0.45),
    Material("glass", _glass, (0.12, 0.15, 0.18), 0.04),  # specular: little diffuse return
    Material("wood", _wood, (0.4, 0.26, 0.15), 0.35),
    Material("metal", _metal, (0.45, 0.46, 0.48), 0.35),
    Material("sign", _sign, (0.85, 0.8, 0.2), 0.95),  # retroreflective sheeting
    Material("bark", _bark, (0.3, 0.22, 0.15), 0.35),
    Material("foliage", _foliage, (0.07, 0.14, 0.05), 0.45),
    Material("grass", _grass, (0.13, 0.21, 0.07), 0.5),
    Material("car_paint", _flat, (0.6, 0.1, 0.1), 0.25),  # tint and reflectivity set per car
    Material("rubber", _flat, (0.04, 0.04, 0.04), 0.05),
    Material("cloth", _concrete, (0.3, 0.3, 0.4), 0.3),
    Material("roof", _roof, (0.35, 0.2, 0.18), 0.2),
    Material("light", _flat, (0.9, 0.9, 0.7), 0.5),
)
MATERIAL_ID = {m.name: i for i, m in enumerate(MATERIALS)}


def albedo(mat_id: np.ndarray, tint: np.ndarray, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Albedo RGB (N, 3) in [0, 1] at hit points p (N, 3) with normals n (N, 3), per-hit material and tint."""
    s, t = plane_coords(p, n)
    lum = np.ones(len(p), np.float32)
    order = np.argsort(mat_id, kind="stable")
    ids, starts = np.unique(mat_id[order], return_index=True)
    bounds = list(starts[1:]) + [len(order)]
    for m, a, b in zip(ids, starts, bounds):
        sel = order[a:b]
        lum[sel] = MATERIALS[int(m)].pattern(s[sel], t[sel])
    # fine grain on every surface (dirt, weathering): real images carry ~2x the gradient energy of clean
    # procedural textures (docs/sim.md, realism)
    lum *= 0.8 + 0.4 * noise2(s + 0.37, t - 0.21, 22.0)
    return np.clip(tint * lum[:, None].astype(np.float32), 0.0, 1.0)
