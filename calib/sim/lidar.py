"""LiDAR models with their real beam layouts, and the return model (noise, dropouts, intensity).

Frame: the LiDAR frame is x forward, y left, z up (as the sensors publish). A spinning sensor starts its
sweep facing backwards (azimuth +180 deg) and turns clockwise seen from above, like a Velodyne; the time of a
point is the fraction of the sweep at its azimuth times the sweep period. Points come out in the sensor
frame at the instant each was measured (raw, not deskewed), so a moving rig shows motion distortion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.errors import InputError


def _hdl64() -> np.ndarray:
    # HDL-64E S2: upper block of 32 lasers +2.0..-8.33 deg, lower block -8.83..-24.33 deg (manual, table A)
    return np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.33, 32)])


_VLP32C = np.array([-25.0, -15.639, -11.31, -8.843, -7.254, -6.148, -5.333, -4.667, -4.0, -3.667, -3.333, -3.0,
                    -2.667, -2.333, -2.0, -1.667, -1.333, -1.0, -0.667, -0.333, 0.0, 0.333, 0.667, 1.0, 1.333,
                    1.667, 2.333, 3.333, 4.667, 7.0, 10.333, 15.0])  # VLP-32C user manual, laser table


def _pandar40() -> np.ndarray:
    # 40-beam roof LiDAR (Hesai Pandar40P layout): sparse at the top and bottom, 1/3 deg in -6..+2 deg
    return np.concatenate([[15, 11, 8, 5, 3, 2], np.linspace(1.67, -6.0, 24), [-7, -8, -9, -10, -11, -12, -13, -14, -19, -25]])


@dataclass(frozen=True)
class LidarModel:
    """A LiDAR: beam elevations (deg), columns per sweep, range limits (m), noise (m), sweep period (s).

    kind ``spinning`` sweeps 360 deg; ``livox`` is a forward-looking non-repetitive rosette (Risley prisms)
    of ``points_per_sweep`` points within ``fov_deg`` (full cone angle).
    """

    name: str
    elevations_deg: np.ndarray
    columns: int
    max_range: float = 120.0
    min_range: float = 0.9
    range_noise_m: float = 0.02
    period_s: float = 0.1
    kind: str = "spinning"
    points_per_sweep: int = 0
    fov_deg: float = 70.4
    random_dropout: float = 0.01

    @property
    def beams(self) -> int:
        return len(self.elevations_deg)


LIDAR_MODELS: dict[str, LidarModel] = {
    "hdl64": LidarModel("hdl64", _hdl64(), 2000, max_range=120.0),
    "vlp32c": LidarModel("vlp32c", _VLP32C, 1800, max_range=200.0),
    "vlp16": LidarModel("vlp16", np.arange(-15.0, 15.1, 2.0), 1800, max_range=100.0, range_noise_m=0.03),
    "os1-64": LidarModel("os1-64", np.linspace(22.5, -22.5, 64), 1024, max_range=120.0, range_noise_m=0.03),
    "os1-128": LidarModel("os1-128", np.linspace(22.5, -22.5, 128), 1024, max_range=120.0, range_noise_m=0.03),
    "pandar40": LidarModel("pandar40", _pandar40(), 1800, max_range=200.0),
    "livox": LidarModel("livox", np.zeros(1), 0, max_range=190.0, kind="livox", points_per_sweep=24000),
}


def get_lidar_model(name: str, column_scale: float = 1.0) -> LidarModel:
    """Look a model up by name; ``column_scale`` < 1 thins the azimuth sampling (faster training scans)."""
    if name not in LIDAR_MODELS:
        raise InputError(f"unknown LiDAR model {name!r}: use one of {', '.join(LIDAR_MODELS)}")
    m = LIDAR_MODELS[name]
    if column_scale == 1.0:
        return m
    from dataclasses import replace

    return replace(m, columns=max(16, int(round(m.columns * column_scale))),
                   points_per_sweep=max(1000, int(round(m.points_per_sweep * column_scale))))


_BEAM_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def beam_directions(model: LidarModel, sweep_index: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit ray directions (N, 3) in the LiDAR frame, per-ray time in the sweep (N,) s and ring (N,) int16.

    Order is column-major (all beams of one firing together), as a spinning sensor publishes them.
    ``sweep_index`` moves the livox rosette on, so consecutive sweeps cover new ground (non-repetitive).
    """
    if model.kind == "livox":
        lasers = 6  # Avia-style: six lasers side by side share the prisms
        n = model.points_per_sweep // lasers
        t = np.repeat(np.arange(n) / n * model.period_s, lasers)
        tg = t + sweep_index * model.period_s
        # two counter-rotating prisms: the deflection is the sum of two rotating vectors (rosette pattern);
        # incommensurate rates make the pattern never repeat, so coverage grows with integration time
        w1, w2 = 2 * np.pi * 211.37, -2 * np.pi * 137.93
        half = np.deg2rad(model.fov_deg / 2) / 2
        off = np.tile(np.deg2rad(np.linspace(-2.5, 2.5, lasers)), n)
        ay = half * (np.cos(w1 * tg) + np.cos(w2 * tg)) + off * 0.5
        az = half * (np.sin(w1 * tg) + np.sin(w2 * tg)) + off
        n = n * lasers
        d = np.stack([np.ones(n), np.tan(ay), np.tan(az)], axis=1)
        d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
        return d, t.astype(np.float32), np.zeros(n, np.int16)
    key = (model.name, model.columns, model.period_s, model.elevations_deg.tobytes())
    if key in _BEAM_CACHE:  # a spinning pattern repeats every sweep; callers must not modify the arrays
        return _BEAM_CACHE[key]
    el = np.deg2rad(model.elevations_deg)
    cols = np.arange(model.columns)
    az = np.pi - 2 * np.pi * cols / model.columns  # start behind, turn clockwise
    AZ, EL = np.meshgrid(az, el, indexing="ij")  # (columns, beams)
    d = np.stack([np.cos(EL) * np.cos(AZ), np.cos(EL) * np.sin(AZ), np.sin(EL)], axis=-1).reshape(-1, 3)
    t = np.repeat(cols / model.columns * model.period_s, len(el)).astype(np.float32)
    ring = np.tile(np.arange(len(el), dtype=np.int16), model.columns)
    _BEAM_CACHE[key] = (d.astype(np.float32), t, ring)
    return _BEAM_CACHE[key]


def lidar_returns(model: LidarModel, t_hit: np.ndarray, cos_inc: np.ndarray, reflectivity: np.ndarray,
                  rng: np.random.Generator, noise: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which rays return, their measured range (m) and intensity in [0, 1].

    Dropouts: no hit (sky), beyond max range, grazing incidence, and a detection probability
    ``1 - exp(-P / 0.02)`` from the received power ``P = reflectivity * cos(incidence) * (40 m / range)^2``
    (dark and far surfaces fade out).
    Intensity is ``reflectivity * (0.6 + 0.4 cos(incidence))`` plus noise: reflectivity times a mild
    incidence falloff (KITTI's road still reads ~0.25 at grazing incidence: the falloff is not Lambertian).
    """
    f32 = np.float32
    r = t_hit
    ok = np.isfinite(r) & (r > model.min_range) & (r < model.max_range) & (cos_inc > 0.02)
    idx = np.flatnonzero(ok)  # noise is drawn for candidate returns only (a third of a scan can be sky)
    ri, ci, refl = r[idx], cos_inc[idx], reflectivity[idx]
    power = refl * ci * (f32(40.0) / np.maximum(ri, f32(1.0))) ** 2
    if noise:
        p_det = (1.0 - np.exp(-power / f32(0.02))) * f32(1.0 - model.random_dropout)
        keep = rng.random(len(idx), dtype=f32) < p_det
        ok[idx[~keep]] = False
    rr = np.array(r, dtype=f32)
    inten = np.zeros(len(r), f32)
    inten[idx] = refl * (f32(0.6) + f32(0.4) * ci)
    if noise:
        rr[idx] += rng.standard_normal(len(idx), dtype=f32) * f32(model.range_noise_m)
        inten[idx] += rng.standard_normal(len(idx), dtype=f32) * f32(0.02)
    return ok, rr, np.clip(inten, 0.0, 1.0)
