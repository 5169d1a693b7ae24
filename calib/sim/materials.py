"""Materials of the synthetic world: procedural albedo textures and LiDAR reflectivity.

Every triangle carries a material id (index into ``MATERIALS``), an RGB tint and a reflectivity factor.
Textures are evaluated at the 3D hit point (triplanar: the pattern is chosen from the two world axes most
parallel to the surface), so meshes need no UVs. ``albedo(mat, p, n)`` returns a (N,) luminance modulation
in [0, 1.2]; the final albedo is ``modulation * tint``. LiDAR intensity is ``reflectivity * falloff(incidence)``
(see calib.sim.lidar), with reflectivity in [0, 1] like KITTI's calibrated intensity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


def _hash3(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray) -> np.ndarray:
    """Integer lattice -> pseudo-random value in [0, 1) (a cheap integer hash, vectorized)."""
    h = (ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFF).astype(np.float64) / 65536.0


def value_noise(p: np.ndarray, scale: float) -> np.ndarray:
    """Trilinear value noise in [0, 1) at points p (N, 3) in metres, feature size ``1/scale`` m."""
    q = p * scale
    i = np.floor(q).astype(np.int64)
    f = q - i
    f = f * f * (3 - 2 * f)  # smoothstep keeps the noise C1 so it does not show the lattice
    out = np.zeros(len(p))
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1 - f[:, 2]
                out += wx * wy * wz * _hash3(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz)
    return out


def fbm(p: np.ndarray, scale: float, octaves: int = 2) -> np.ndarray:
    """Fractal noise in about [0, 1): ``octaves`` octaves of value noise, each twice as fine."""
    out, amp, tot = np.zeros(len(p)), 1.0, 0.0
    for o in range(octaves):
        out += amp * value_noise(p + 17.3 * o, scale * 2**o)
        tot += amp
        amp *= 0.5
    return out / tot


def _plane_coords(p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triplanar (s, t) coordinates: horizontal along the surface and up (z) for walls, (x, y) for floors."""
    vertical = np.abs(n[:, 2]) < 0.7
    # along-wall coordinate: project onto the horizontal tangent (-n_y, n_x)
    nh = np.linalg.norm(n[:, :2], axis=1) + 1e-9
    s_wall = (-p[:, 0] * n[:, 1] + p[:, 1] * n[:, 0]) / nh
    s = np.where(vertical, s_wall, p[:, 0])
    t = np.where(vertical, p[:, 2], p[:, 1])
    return s, t


def _asphalt(p, n):
    return 0.75 + 0.35 * fbm(p, 6.0) + 0.15 * (value_noise(p, 40.0) - 0.5)


def _paint(p, n):
    return 0.95 + 0.1 * value_noise(p, 20.0)


def _concrete(p, n):
    return 0.85 + 0.25 * fbm(p, 3.0)


def _paving(p, n):
    s, t = _plane_coords(p, n)
    grout = (np.abs(np.mod(s, 0.4) - 0.2) > 0.19) | (np.abs(np.mod(t, 0.4) - 0.2) > 0.19)
    return np.where(grout, 0.55, 0.85 + 0.2 * value_noise(p, 2.5))


def _brick(p, n):
    s, t = _plane_coords(p, n)
    row = np.floor(t / 0.075)
    s = s + 0.12 * (row % 2)  # running bond: every other course shifted by half a brick
    mortar = (np.mod(t, 0.075) < 0.012) | (np.mod(s, 0.24) < 0.012)
    brick = 0.8 + 0.35 * _hash3(np.floor(s / 0.24).astype(np.int64), row.astype(np.int64), np.zeros_like(row, np.int64))
    return np.where(mortar, 1.25, brick)


def _plaster(p, n):
    return 0.9 + 0.15 * fbm(p, 1.5) + 0.05 * value_noise(p, 30.0)


def _glass(p, n):
    return 0.6 + 0.5 * fbm(p, 0.7)  # reflections of the street, faked as slow noise


def _wood(p, n):
    s, t = _plane_coords(p, n)
    return 0.8 + 0.25 * np.sin(40.0 * s + 6.0 * value_noise(p, 3.0)) ** 2


def _metal(p, n):
    return 0.9 + 0.1 * value_noise(p, 5.0)


def _sign(p, n):
    s, t = _plane_coords(p, n)
    return np.where((np.mod(s, 0.5) < 0.25) ^ (np.mod(t, 0.5) < 0.25), 1.0, 0.7)


def _bark(p, n):
    return 0.7 + 0.4 * value_noise(p * np.array([8.0, 8.0, 1.0]), 3.0)


def _foliage(p, n):
    return 0.55 + 0.6 * fbm(p, 4.0, 3)


def _grass(p, n):
    return 0.7 + 0.4 * fbm(p, 2.0, 3)


def _flat(p, n):
    return np.ones(len(p))


def _roof(p, n):
    s, t = _plane_coords(p, n)
    return 0.8 + 0.2 * (np.mod(t, 0.3) < 0.03) + 0.1 * value_noise(p, 4.0)


@dataclass(frozen=True)
class Material:
    """A surface kind: ``pattern(p (N,3), n (N,3)) -> (N,)`` luminance, default RGB tint, LiDAR reflectivity."""

    name: str
    pattern: Callable[[np.ndarray, np.ndarray], np.ndarray]
    tint: tuple[float, float, float]
    reflectivity: float


MATERIALS: tuple[Material, ...] = (
    Material("asphalt", _asphalt, (0.16, 0.16, 0.17), 0.08),
    Material("lane_paint", _paint, (0.85, 0.85, 0.8), 0.75),  # retroreflective beads: bright in LiDAR
    Material("concrete", _concrete, (0.5, 0.49, 0.46), 0.25),
    Material("paving", _paving, (0.45, 0.42, 0.4), 0.22),
    Material("brick", _brick, (0.55, 0.27, 0.18), 0.2),
    Material("plaster", _plaster, (0.75, 0.7, 0.6), 0.35),
    Material("glass", _glass, (0.12, 0.15, 0.18), 0.03),  # specular: little diffuse return
    Material("wood", _wood, (0.4, 0.26, 0.15), 0.2),
    Material("metal", _metal, (0.45, 0.46, 0.48), 0.3),
    Material("sign", _sign, (0.85, 0.8, 0.2), 0.95),  # retroreflective sheeting
    Material("bark", _bark, (0.3, 0.22, 0.15), 0.2),
    Material("foliage", _foliage, (0.18, 0.35, 0.12), 0.3),
    Material("grass", _grass, (0.25, 0.4, 0.15), 0.35),
    Material("car_paint", _flat, (0.6, 0.1, 0.1), 0.25),  # tint and reflectivity set per car
    Material("rubber", _flat, (0.04, 0.04, 0.04), 0.04),
    Material("cloth", _concrete, (0.3, 0.3, 0.4), 0.2),
    Material("roof", _roof, (0.35, 0.2, 0.18), 0.15),
    Material("light", _flat, (0.9, 0.9, 0.7), 0.5),
)
MATERIAL_ID = {m.name: i for i, m in enumerate(MATERIALS)}


def albedo(mat_id: np.ndarray, tint: np.ndarray, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Albedo RGB (N, 3) in [0, 1] at hit points p (N, 3) with normals n (N, 3), per-hit material and tint."""
    out = np.empty((len(p), 3))
    lum = np.ones(len(p))
    for m in np.unique(mat_id):
        sel = mat_id == m
        lum[sel] = MATERIALS[int(m)].pattern(p[sel], n[sel])
    out[:] = tint * lum[:, None]
    return np.clip(out, 0.0, 1.0)
