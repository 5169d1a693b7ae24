"""Ray casting with Open3D's RaycastingScene (CPU, headless): LiDAR scans and shaded camera images.

One ray per LiDAR beam and per camera pixel. Camera rays come from distorted pixel coordinates through
``calib.geometry.camera.pixel_rays``, so the rendered image has exactly the camera's distortion. Shading:
Lambertian sun + sky dome, cast shadows from a second ray toward the sun, then exposure, white balance,
sensor noise, blur and JPEG artefacts (calib.sim.lighting).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calib._open3d import open3d
from calib.geometry.camera import pixel_rays
from calib.sim.lidar import LidarModel, beam_directions, lidar_returns
from calib.sim.materials import MATERIAL_ID, albedo
from calib.sim.meshes import MeshBuilder
from calib.types import CameraModel

_GLASS = MATERIAL_ID["glass"]
_PAINT = MATERIAL_ID["car_paint"]
_LIGHT = MATERIAL_ID["light"]


def rotate(d: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rows of d (N, 3) rotated by R (3, 3), float32. Written out because a BLAS matmul with an inner
    dimension of 3 spends more time waking its thread pool than computing on a busy machine."""
    R = np.asarray(R, np.float32)
    return d[:, 0:1] * R[:, 0] + d[:, 1:2] * R[:, 1] + d[:, 2:3] * R[:, 2]


def dot3(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """a (..., 3) . v (3,) without BLAS (see rotate)."""
    return a[..., 0] * v[0] + a[..., 1] * v[1] + a[..., 2] * v[2]


class SimScene:
    """A frozen triangle scene ready for ray casting, with per-triangle material, tint and reflectivity."""

    def __init__(self, mesh: MeshBuilder, nthreads: int = 0) -> None:
        o3d = open3d()
        v, t, self.material, self.tint, self.reflectivity = mesh.arrays()
        self.num_triangles = len(t)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(t))
        self._o3c = o3d.core
        self.nthreads = nthreads

    def _rays(self, origins: np.ndarray, dirs: np.ndarray):
        rays = np.empty((len(dirs), 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = dirs
        return self._o3c.Tensor.from_numpy(rays)

    def cast(self, origins: np.ndarray, dirs: np.ndarray, shading: bool = True) -> dict[str, np.ndarray]:
        """First hits of rays: origins (N, 3) or (3,), unit dirs (N, 3), world frame.

        Returns t (N,) m (inf: no hit), hit bool, normal (N, 3) facing the ray, cos_inc (N,) and
        reflectivity (N,) (zero where no hit); with ``shading`` also material (N,) and tint (N, 3).
        """
        ans = self._scene.cast_rays(self._rays(origins, dirs), nthreads=self.nthreads)
        t = ans["t_hit"].numpy()
        hit = np.isfinite(t)
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        prim[~hit] = 0
        n = ans["primitive_normals"].numpy()
        dot = np.einsum("ij,ij->i", n, dirs.astype(np.float32, copy=False))
        n *= np.where(dot > 0, -1.0, 1.0).astype(np.float32)[:, None]  # normals face the viewer
        cos_inc = np.abs(dot) * hit
        out = {"t": t, "hit": hit, "normal": n, "cos_inc": cos_inc, "reflectivity": self.reflectivity[prim] * hit}
        if shading:
            out["material"] = self.material[prim]
            out["tint"] = self.tint[prim]
        return out

    def occluded(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """True where the ray from origin along dir hits anything (shadow rays)."""
        return self._scene.test_occlusions(self._rays(origins, dirs), nthreads=self.nthreads).numpy().astype(bool)


@dataclass
class Scan:
    """A rendered LiDAR sweep in the LiDAR frame: xyz (N, 3) f32, intensity (N,) f32, time_s (N,) f32, ring."""

    xyz: np.ndarray
    intensity: np.ndarray
    time_s: np.ndarray
    ring: np.ndarray


def render_lidar(scene: SimScene, model: LidarModel, T_world_lidar: np.ndarray, rng: np.random.Generator,
                 pose_at: Callable[[np.ndarray], np.ndarray] | None = None, sweep_index: int = 0,
                 noise: bool = True) -> Scan:
    """Cast one sweep. ``pose_at(time_s (N,)) -> T_world_lidar (N, 4, 4)`` gives the pose of each firing
    (motion distortion); without it the whole sweep is taken from ``T_world_lidar``."""
    d_l, t_s, ring = beam_directions(model, sweep_index)
    if pose_at is None:
        d_w = rotate(d_l, T_world_lidar[:3, :3])
        o_w = T_world_lidar[:3, 3]
    else:
        T = pose_at(t_s.astype(np.float64))
        d_w = np.einsum("nij,nj->ni", T[:, :3, :3], d_l)
        o_w = T[:, :3, 3]
    hit = scene.cast(o_w, d_w, shading=False)
    ok, r, inten = lidar_returns(model, hit["t"], hit["cos_inc"], hit["reflectivity"], rng, noise)
    xyz = (d_l[ok] * r[ok, None]).astype(np.float32)
    return Scan(xyz, inten[ok], t_s[ok], ring[ok])


_RAY_CACHE: dict[tuple, np.ndarray] = {}


def camera_rays(camera: CameraModel) -> np.ndarray:
    """Unit rays (H*W, 3) in the optical frame for every pixel centre (OpenCV: centre of pixel (x, y) is (x, y))."""
    key = (camera.width, camera.height, camera.distortion_model, camera.K.tobytes(), camera.D.tobytes())
    if key not in _RAY_CACHE:
        if len(_RAY_CACHE) > 64:
            _RAY_CACHE.clear()
        u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
        _RAY_CACHE[key] = pixel_rays(np.stack([u.ravel(), v.ravel()], axis=1), camera).astype(np.float32)
    return _RAY_CACHE[key]


@dataclass
class Lighting:
    """Sun direction (unit, world, pointing to the sun), sun and sky radiance (RGB), haze distance (m)."""

    sun_dir: np.ndarray
    sun_rgb: np.ndarray
    sky_rgb: np.ndarray
    horizon_rgb: np.ndarray
    haze_m: float = 600.0
    shadows: bool = True


def random_lighting(rng: np.random.Generator) -> Lighting:
    """Sun anywhere from 12 deg to 70 deg high; now and then overcast (no hard shadows, grey sky)."""
    el = np.deg2rad(rng.uniform(12, 70))
    az = rng.uniform(0, 2 * np.pi)
    sun = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    if rng.random() < 0.2:
        g = rng.uniform(0.7, 1.0)
        return Lighting(sun, np.array([0.15, 0.15, 0.15]) * g, np.array([1.0, 1.02, 1.06]) * g,
                        np.array([1.3, 1.31, 1.33]) * g, rng.uniform(250, 600), shadows=False)
    warm = max(0.0, 1.0 - np.sin(el) * 2)  # low sun is warmer
    sun_rgb = np.array([1.0, 0.93 - 0.15 * warm, 0.85 - 0.3 * warm]) * rng.uniform(2.2, 3.2)
    # sky radiance relative to a sunlit white wall (~sun/pi ~ 0.9): a bright sky clips like a real one
    return Lighting(sun, sun_rgb, np.array([0.5, 0.7, 1.2]) * rng.uniform(1.0, 2.0),
                    np.array([1.2, 1.25, 1.35]) * rng.uniform(1.2, 2.8), rng.uniform(500, 1500))


def sky_colour(d: np.ndarray, light: Lighting) -> np.ndarray:
    """Sky radiance (N, 3) for world directions d (N, 3): horizon-to-zenith gradient plus a sun glow."""
    f32 = np.float32
    w = (1 - np.clip(d[:, 2], 0.0, 1.0)[:, None]) ** 2
    base = light.horizon_rgb.astype(f32) * w + light.sky_rgb.astype(f32) * (1 - w)
    glow = np.clip(dot3(d, light.sun_dir.astype(f32)), 0.0, 1.0)[:, None] ** 64 * (light.sun_rgb * 0.8).astype(f32)
    return (base + glow).astype(f32)


def render_radiance(scene: SimScene, camera: CameraModel, T_world_cam: np.ndarray, light: Lighting
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Linear radiance (H, W, 3) f32 and depth (H, W) f32 (optical z in m; inf for sky) of the camera's view.

    ``T_world_cam`` (4, 4), or (H, 4, 4): one pose per pixel row (a rolling shutter reads its rows out one
    after another while the car moves)."""
    f32 = np.float32
    sun_dir, sun_rgb = light.sun_dir.astype(f32), light.sun_rgb.astype(f32)
    d_c = camera_rays(camera)
    if T_world_cam.ndim == 3:
        if len(T_world_cam) != camera.height:
            raise ValueError(f"one pose per row: {len(T_world_cam)} poses for {camera.height} rows")
        rows = np.repeat(np.arange(camera.height), camera.width)
        d_w = np.einsum("nij,nj->ni", T_world_cam[rows, :3, :3].astype(f32), d_c)
        o = T_world_cam[rows, :3, 3].astype(f32)
    else:
        R, o = T_world_cam[:3, :3], T_world_cam[:3, 3].astype(f32)
        d_w = rotate(d_c, R)
    hit = scene.cast(o, d_w)
    h = hit["hit"]
    out = np.empty((len(d_w), 3), f32)
    out[~h] = sky_colour(d_w[~h], light)
    dh, th = d_w[h], hit["t"][h]
    p = (o[h] if o.ndim == 2 else o) + dh * th[:, None]  # float32 is ample: 0.1 mm at 500 m
    n = hit["normal"][h]
    mat = hit["material"][h]
    alb = albedo(mat, hit["tint"][h], p, n)
    ndl = np.clip(dot3(n, sun_dir), 0.0, 1.0)
    if light.shadows:  # second ray toward the sun from just above the surface
        lit = np.flatnonzero(ndl > 0)
        occ = scene.occluded(p[lit] + n[lit] * f32(0.02), np.broadcast_to(sun_dir, (len(lit), 3)))
        ndl[lit[occ]] = 0.0
    # sky light: a crude ambient term that is darker on faces turned down
    amb = (light.sky_rgb * 0.25 + light.horizon_rgb * 0.1).astype(f32)
    rad = alb * (sun_rgb * ndl[:, None] + amb * (f32(0.6) + f32(0.4) * n[:, 2:3]))
    spec = (mat == _GLASS) | (mat == _PAINT)
    if spec.any():  # mirror-like surfaces show a bit of sky (Fresnel grows at grazing angles)
        dv, ns = dh[spec], n[spec]
        refl_dir = dv - 2 * np.einsum("ij,ij->i", dv, ns)[:, None] * ns
        fres = 0.08 + 0.5 * (1 - hit["cos_inc"][h][spec]) ** 5
        rad[spec] += fres[:, None] * sky_colour(refl_dir, light)
    rad[mat == _LIGHT] += 0.3
    haze = 1.0 - np.exp(-th / f32(light.haze_m))
    out[h] = rad * (1 - haze[:, None]) + light.horizon_rgb.astype(f32) * haze[:, None]
    depth = np.where(h, hit["t"] * d_c[:, 2], np.inf).astype(f32)
    return out.reshape(camera.height, camera.width, 3), depth.reshape(camera.height, camera.width)

