"""Perturbation protocols (design.md table): where the initial guess ``T_init`` sits around the truth.

Torch-free: the eval engineer and the pipeline import it without the network.

Every protocol perturbs the LiDAR side: ``T_init = T_cam_lidar_gt @ T_delta`` where ``T_delta`` is a rigid
motion *in the LiDAR frame* (the cloud is moved before the true extrinsic maps it into the camera). The
LiDAR's up axis is its +z (x forward, z up, the ROS REP-103 convention every rig in data/real follows).
The network then sees ``xyz_prior = T_init @ xyz_lidar`` and must recover
``T_cam_prior = T_gt @ inv(T_init)``.
"""

from __future__ import annotations

import numpy as np

from calib.geometry.se3 import R_from_rpy, check_rigid, make_T

PROTOCOLS = ("i2p", "calib-global", "calib-prior")

# (yaw range, roll/pitch range) in degrees, translation range in metres; design.md table.
_SPEC = {
    # CorrI2P/CoFiI2P: yaw U(-180, 180) about the up axis, translation U(-10, 10) m in the ground plane.
    "i2p": dict(yaw_deg=180.0, rp_deg=0.0, t_xy_m=10.0, t_z_m=0.0),
    # the tool's default, no prior at all.
    "calib-global": dict(yaw_deg=180.0, rp_deg=15.0, t_xy_m=2.0, t_z_m=2.0),
    # a rough CAD/URDF prior: +-15 deg per axis, +-0.5 m per axis.
    "calib-prior": dict(yaw_deg=15.0, rp_deg=15.0, t_xy_m=0.5, t_z_m=0.5),
}


def _check_protocol(protocol: str) -> dict:
    if protocol not in _SPEC:
        raise ValueError(f"unknown protocol {protocol!r}: use one of {', '.join(PROTOCOLS)}")
    return _SPEC[protocol]


def sample_delta(protocol: str, rng: np.random.Generator) -> np.ndarray:
    """One perturbation ``T_delta`` (4, 4) in the LiDAR frame, drawn per the protocol's ranges."""
    s = _check_protocol(protocol)
    yaw = np.deg2rad(rng.uniform(-s["yaw_deg"], s["yaw_deg"]))
    roll = np.deg2rad(rng.uniform(-s["rp_deg"], s["rp_deg"])) if s["rp_deg"] > 0 else 0.0
    pitch = np.deg2rad(rng.uniform(-s["rp_deg"], s["rp_deg"])) if s["rp_deg"] > 0 else 0.0
    t = np.array(
        [
            rng.uniform(-s["t_xy_m"], s["t_xy_m"]),
            rng.uniform(-s["t_xy_m"], s["t_xy_m"]),
            rng.uniform(-s["t_z_m"], s["t_z_m"]) if s["t_z_m"] > 0 else 0.0,
        ]
    )
    return make_T(R_from_rpy(roll, pitch, yaw), t)


def sample_init(T_cam_lidar_gt: np.ndarray, protocol: str, rng: np.random.Generator) -> np.ndarray:
    """Initial guess ``T_init`` (4, 4) = ``T_cam_lidar_gt @ T_delta`` for one test or training sample.

    T_cam_lidar_gt: (4, 4) rigid, maps LiDAR points into the camera optical frame.
    protocol: ``i2p`` | ``calib-global`` | ``calib-prior``. rng: numpy Generator (the caller seeds it).
    """
    T_gt = check_rigid(np.asarray(T_cam_lidar_gt, dtype=np.float64), "T_cam_lidar_gt")
    return T_gt @ sample_delta(protocol, rng)


def sample_seed(seed: int, index: int) -> int:
    """The per-sample seed of ``fixed_inits``: stable across numpy versions (SeedSequence of (seed, index))."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def fixed_inits(T_cam_lidar_gt: np.ndarray, protocol: str, seed: int, count: int) -> np.ndarray:
    """``count`` reproducible initial guesses (count, 4, 4) for a test set.

    Sample i uses ``np.random.default_rng(sample_seed(seed, i))``, so adding samples never changes the
    earlier ones; save (seed, i) with every result.
    """
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    T_gt = np.asarray(T_cam_lidar_gt, dtype=np.float64)
    return np.stack(
        [sample_init(T_gt, protocol, np.random.default_rng(sample_seed(seed, i))) for i in range(count)]
    ) if count else np.zeros((0, 4, 4))


def sample_mixed_init(
    T_cam_lidar_gt: np.ndarray, rng: np.random.Generator, mix: dict[str, float] | None = None
) -> tuple[np.ndarray, str]:
    """Training: pick a protocol with probability ``mix`` (default 70/30 calib-prior/calib-global), sample it."""
    mix = mix or {"calib-prior": 0.7, "calib-global": 0.3}
    names = list(mix)
    p = np.array([mix[n] for n in names], dtype=np.float64)
    name = names[int(rng.choice(len(names), p=p / p.sum()))]
    return sample_init(T_cam_lidar_gt, name, rng), name
