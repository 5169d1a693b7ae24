"""Sensor rigs: where the LiDAR and the camera sit on the vehicle, and the camera's intrinsics.

Vehicle frame: x forward, y left, z up, origin on the ground below the rear axle. ``T_vehicle_lidar`` maps
LiDAR points into the vehicle frame; ``T_vehicle_cam`` maps optical-frame points (x right, y down, z
forward) into the vehicle frame. The ground truth is ``T_cam_lidar = inv(T_vehicle_cam) @ T_vehicle_lidar``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.errors import InputError
from calib.geometry.camera import distort_normalized, monotonic_to
from calib.geometry.se3 import T_OPTICAL_FROM_BODY, R_from_rpy, invert, make_T
from calib.sim.lidar import LIDAR_MODELS
from calib.types import CameraModel


@dataclass
class Rig:
    """A LiDAR model name and pose, a camera model and pose, both on the vehicle."""

    lidar_model: str
    T_vehicle_lidar: np.ndarray
    camera: CameraModel
    T_vehicle_cam: np.ndarray
    name: str = "random"

    @property
    def T_cam_lidar(self) -> np.ndarray:
        return invert(self.T_vehicle_cam) @ self.T_vehicle_lidar


def camera_pose(xyz, roll_deg: float = 0.0, pitch_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """T_vehicle_cam for a camera at ``xyz`` whose body (x forward, z up) has the given URDF roll/pitch/yaw;
    the optical axis is the body's x axis (pitch > 0 looks down)."""
    R_body = R_from_rpy(*np.deg2rad([roll_deg, pitch_deg, yaw_deg]))
    # T_body_optical = inv(T_OPTICAL_FROM_BODY): optical z is body x
    return make_T(R_body @ T_OPTICAL_FROM_BODY[:3, :3].T, np.asarray(xyz, float))


def lidar_pose(xyz, roll_deg: float = 0.0, pitch_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    return make_T(R_from_rpy(*np.deg2rad([roll_deg, pitch_deg, yaw_deg])), np.asarray(xyz, float))


def kitti_like() -> Rig:
    """KITTI's rig: HDL-64E on the roof at 1.73 m, camera 2 (rectified, P2's K) 0.27 m ahead, 8 cm lower."""
    K = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])
    cam = CameraModel(K, np.zeros(5), 1242, 375, "plumb_bob")
    return Rig("hdl64", lidar_pose((0.0, 0.0, 1.73)), cam,
               camera_pose((0.27, 0.06, 1.65), 0.2, 0.3, -0.15), name="kitti_like")


def small() -> Rig:
    """A light rig for tests and demos: VLP-16 on the roof, 320x240 forward camera with 90 deg FOV."""
    cam = CameraModel(np.array([[160.0, 0, 159.5], [0, 160.0, 119.5], [0, 0, 1]]), np.zeros(5), 320, 240, "plumb_bob")
    return Rig("vlp16", lidar_pose((0.0, 0.0, 1.8)), cam, camera_pose((0.3, 0.0, 1.6), 0.0, 2.0, 0.0), name="small")


def _kitti_mount(name: str, cam_xyz, cam_rpy_deg, lidar_roll_deg: float = 0.0) -> Rig:
    """kitti_like's LiDAR (roof, 1.73 m; rolled ``lidar_roll_deg``) and camera model, the camera mounted
    at ``cam_xyz`` with URDF roll/pitch/yaw ``cam_rpy_deg``: the bench's other mounts."""
    return Rig("hdl64", lidar_pose((0.0, 0.0, 1.73), lidar_roll_deg, 0.0, 0.0), kitti_like().camera,
               camera_pose(cam_xyz, *cam_rpy_deg), name=name)


def oblique() -> Rig:
    """kitti_like's sensors and lever arm, the camera turned 20 deg left and pitched 4 deg down, the LiDAR
    rolled 1 deg: a mount no yaw hypothesis of a no-prior run starts near (tools/bench_run.py)."""
    return _kitti_mount("oblique", (0.27, 0.06, 1.65), (0.2, 4.0, 20.0), lidar_roll_deg=1.0)


def side() -> Rig:
    """kitti_like's sensors, the camera looking out of the left side (yaw 90 deg), pitched 5 deg down, 0.36 m
    from the LiDAR: a camera of a surround rig, whose image moves across the view as the car drives."""
    return _kitti_mount("side", (0.02, 0.35, 1.64), (-0.4, 5.0, 90.0))


def rear() -> Rig:
    """kitti_like's sensors, the camera looking back (yaw 180 deg), pitched 8 deg down, 0.38 m behind the
    LiDAR: the view recedes as the car drives, as the front camera's would in reverse."""
    return _kitti_mount("rear", (-0.36, -0.03, 1.61), (0.3, 8.0, 179.2))


def rear_far() -> Rig:
    """rear's camera on the tailgate, 1.1 m behind and 0.5 m below the LiDAR: a lever arm beyond what a
    no-prior run searches (RunConfig.colocated_max_trans_m), so only a prior can solve it."""
    return _kitti_mount("rear_far", (-1.05, 0.02, 1.25), (0.3, 8.0, 179.2))


def wide() -> Rig:
    """kitti_like's LiDAR with a wide windshield camera of a modern car: 960 x 540, 100 deg across, strong
    barrel distortion (plumb_bob k1 -0.28, as a wide automotive lens calibrated with OpenCV), mounted
    0.45 m ahead of and 0.15 m below the LiDAR, pitched 3 deg down."""
    D = np.array([-0.28, 0.075, 0.0004, -0.0003, -0.008])
    return Rig("hdl64", lidar_pose((0.0, 0.0, 1.73)), camera_across(960, 540, 100.0, D, "plumb_bob"),
               camera_pose((0.45, -0.02, 1.58), -0.3, 3.0, 0.4), name="wide")


def fisheye() -> Rig:
    """kitti_like's LiDAR with a fisheye of a roof sensor pod: 960 x 720, 180 deg across (equidistant,
    cv2.fisheye's Kannala-Brandt k1..k4), 0.25 m ahead of and 0.2 m below the LiDAR, pitched 15 deg down."""
    D = np.array([0.035, -0.012, 0.004, -0.0006])
    return Rig("hdl64", lidar_pose((0.0, 0.0, 1.73)), camera_across(960, 720, 180.0, D, "equidistant"),
               camera_pose((0.25, 0.01, 1.53), 0.5, 15.0, -0.6), name="fisheye")


def camera_across(width: int, height: int, hfov_deg: float, D: np.ndarray, model: str) -> CameraModel:
    """A centred camera whose image spans ``hfov_deg`` across its width under distortion D."""
    half = np.deg2rad(hfov_deg / 2)
    probe = CameraModel(np.eye(3), D, width, height, model)
    if model == "equidistant":  # the edge's ray at angle `half` off the axis: radius theta_d(half)
        t2 = half * half
        xd = half * (1 + t2 * (D[0] + t2 * (D[1] + t2 * (D[2] + t2 * D[3]))))
    else:
        xd = distort_normalized(np.array([[np.tan(half), 0.0]]), probe)[0, 0]
    f = (width / 2) / xd
    return CameraModel(np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]]), D, width,
                       height, model)


RIG_PRESETS = {"kitti_like": kitti_like, "small": small, "oblique": oblique, "side": side, "rear": rear,
               "rear_far": rear_far, "wide": wide, "fisheye": fisheye}


def get_rig(name: str) -> Rig:
    if name not in RIG_PRESETS:
        raise InputError(f"unknown rig preset {name!r}: use one of {', '.join(RIG_PRESETS)}")
    return RIG_PRESETS[name]()


def random_camera(rng: np.random.Generator, width: int, height: int, hfov_deg: tuple[float, float] = (40.0, 120.0),
                  distortion: tuple[str, ...] = ("none", "plumb_bob", "equidistant")) -> CameraModel:
    """Intrinsics with a horizontal FOV in ``hfov_deg`` and a random distortion model and coefficients."""
    hfov = np.deg2rad(rng.uniform(*hfov_deg))
    model = str(rng.choice(list(distortion)))
    if model == "equidistant":
        D = np.r_[rng.normal(0, 0.03), rng.normal(0, 0.01), rng.normal(0, 0.003), 0.0]
    elif model == "plumb_bob":
        D = np.r_[rng.uniform(-0.3, 0.1), rng.uniform(-0.05, 0.1), rng.normal(0, 0.001, 2), 0.0]
        if hfov > np.deg2rad(95):  # a wide pinhole with strong radial terms folds over: keep it mild
            D[:2] *= 0.25
    else:
        D = np.zeros(5)
        model = "plumb_bob"
    half = hfov / 2
    probe = CameraModel(np.eye(3), D, width, height, model)
    x_edge = np.tan(half) if model != "equidistant" else np.tan(min(half, np.deg2rad(85)))
    for _ in range(6):
        probe = CameraModel(np.eye(3), D, width, height, model)
        r_corner = x_edge * np.hypot(1.0, height / width) * 1.15
        if model == "equidistant" or monotonic_to(probe, r_corner):
            break
        D = D * 0.5
    xd = distort_normalized(np.array([[x_edge, 0.0]]), probe)[0, 0]
    fx = (width / 2) / xd
    fy = fx * (1 + rng.normal(0, 0.003))
    cx = (width - 1) / 2 + rng.normal(0, 0.01 * width)
    cy = (height - 1) / 2 + rng.normal(0, 0.01 * height)
    return CameraModel(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]]), D, width, height, model)


def random_rig(rng: np.random.Generator, width: int, height: int, lidar_models: tuple[str, ...] = ("hdl64",),
               hfov_deg: tuple[float, float] = (40.0, 120.0),
               distortion: tuple[str, ...] = ("none", "plumb_bob", "equidistant"),
               camera: CameraModel | None = None) -> Rig:
    """A random vehicle: LiDAR on the roof or the bumper (yawed and tilted on its mount now and then),
    a camera anywhere on the body facing any direction (mostly forward); ``camera`` fixes the intrinsics."""
    model = str(rng.choice(list(lidar_models)))
    if model not in LIDAR_MODELS:
        raise InputError(f"unknown LiDAR model {model!r}: use one of {', '.join(LIDAR_MODELS)}")
    livox = LIDAR_MODELS[model].kind == "livox"
    if rng.random() < 0.75:  # roof
        xyz = (rng.uniform(-0.6, 1.2), rng.uniform(-0.3, 0.3), rng.uniform(1.55, 2.2))
        tilt = rng.normal(0, 4.0, 2) if rng.random() < 0.4 else rng.normal(0, 0.5, 2)
    else:  # front bumper, often pitched down to see the road
        xyz = (rng.uniform(2.8, 3.6), rng.uniform(-0.5, 0.5), rng.uniform(0.4, 0.9))
        tilt = np.array([rng.normal(0, 2.0), rng.uniform(-2.0, 10.0)])
    lidar_yaw = rng.uniform(-180, 180) if (rng.random() < 0.4 and not livox) else rng.normal(0, 2.0)
    T_vl = lidar_pose(xyz, tilt[0], tilt[1], lidar_yaw)
    cam = random_camera(rng, width, height, hfov_deg, distortion) if camera is None else camera
    if livox:  # a forward-looking LiDAR must share the camera's view
        cam_yaw = lidar_yaw + rng.normal(0, 12.0)
    else:
        cam_yaw = rng.normal(0, 3.0) if rng.random() < 0.6 else rng.uniform(-180, 180)
    cxyz = np.array([rng.uniform(-0.8, 2.0), rng.uniform(-0.9, 0.9), rng.uniform(1.1, 2.0)])
    if rng.random() < 0.2:
        cxyz += rng.normal(0, 0.5, 3) * [1, 1, 0.2]  # a camera far from the LiDAR: large translation
    T_vc = camera_pose(cxyz, rng.normal(0, 2.0), rng.uniform(-6.0, 12.0), cam_yaw)
    return Rig(model, T_vl, cam, T_vc)
