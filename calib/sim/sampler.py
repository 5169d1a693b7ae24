"""Random synthetic training samples: camera image + LiDAR scan of the same scene, exact ground truth.

API (for calib/train and anyone who needs synthetic data)::

    from calib.sim.sampler import SimSampler
    s = SimSampler(seed=0, image_size=(160, 512), lidar_model="hdl64")   # or "random", or a tuple of names
    d = s.sample(index)          # deterministic per (seed, index); any int index >= 0
    d["image"]            uint8 (H, W, 3) RGB
    d["xyz"]              float32 (N, 3) points in the LiDAR frame (x fwd, y left, z up), m
    d["intensity"]        float32 (N,) in [0, 1]
    d["K"]                float64 (3, 3);  d["D"] float64 (n,);  d["distortion_model"] str
                          ("plumb_bob" k1 k2 p1 p2 k3, or "equidistant" k1..k4; OpenCV conventions)
    d["T_cam_lidar"]      float64 (4, 4), maps LiDAR points into the camera optical frame
    extras: "time_s" (N,) f32 point time relative to the image (s), "ring" (N,) i16, "lidar_model" str,
            "camera" CameraModel, "scene" int, "T_world_lidar" (4, 4),
            "depth" (H, W) f32 camera z-depth in m (inf = sky) when return_depth=True

A scene (one procedural street, 40-70 ms CPU to build) is reused for ``views_per_scene`` consecutive
indices; per view the vehicle pose, rig (LiDAR mount, camera pose), LiDAR model, lighting and imaging
artefacts are all redrawn; the intrinsics (FOV 40-120 deg, none / plumb_bob / equidistant distortion)
come from a pool of ``cameras_per_scene`` cameras per scene (None: new ones every view). Rendering uses
``nthreads`` CPU threads (0: all). ``motion_distortion=True`` sweeps the LiDAR from a moving, turning
vehicle (points raw, in the sensor frame at their own time; T_cam_lidar holds at time_s = 0).
``len(s)`` is ``num_samples`` (for a torch Dataset, see calib.sim.dataset).
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from calib.errors import InputError
from calib.geometry.se3 import R_from_rpy, make_T
from calib.sim.imaging import develop, random_imaging
from calib.sim.lidar import LIDAR_MODELS, get_lidar_model
from calib.sim.render import SimScene, random_lighting, render_lidar, render_radiance
from calib.sim.rig import Rig, random_camera, random_rig
from calib.sim.world import World, make_world


def random_vehicle_pose(world: World, rng: np.random.Generator) -> np.ndarray:
    """T_world_vehicle: in a lane of the main street facing along it, or turning at an intersection;
    never inside another car (redrawn up to 30 times)."""
    for _ in range(30):
        if world.intersections_x and rng.random() < 0.2:
            xi = float(rng.choice(world.intersections_x))
            x, y, yaw = xi + rng.normal(0, 2.0), rng.normal(0, 2.0), rng.uniform(-np.pi, np.pi)
        else:
            y = float(rng.choice(world.lanes_y)) + rng.normal(0, 0.3)
            x = rng.uniform(5.0, world.length_m - 5.0)
            yaw = (0.0 if y < 0 else np.pi) + rng.normal(0, 0.06)
        if world.clear_of_traffic(np.array([x + 1.3 * np.cos(yaw), y + 1.3 * np.sin(yaw)]), radius=4.0):
            break
    return make_T(R_from_rpy(rng.normal(0, 0.01), rng.normal(0, 0.01), yaw), np.array([x, y, 0.0]))


class SimSampler:
    """Deterministic synthetic samples; see the module docstring for the returned dict."""

    def __init__(self, seed: int, image_size: tuple[int, int] = (160, 512), lidar_model: str | tuple[str, ...] = "hdl64",
                 views_per_scene: int = 32, num_samples: int = 100_000, hfov_deg: tuple[float, float] = (40.0, 120.0),
                 distortion: tuple[str, ...] = ("none", "plumb_bob", "equidistant"), column_scale: float = 1.0,
                 return_depth: bool = False, nthreads: int = 0, cache_scenes: int = 2,
                 cameras_per_scene: int | None = 4, motion_distortion: bool = False, fixed_rig: Rig | None = None
                 ) -> None:
        if lidar_model == "random":
            lidar_model = tuple(LIDAR_MODELS)
        self.lidar_models = (lidar_model,) if isinstance(lidar_model, str) else tuple(lidar_model)
        for m in self.lidar_models:
            get_lidar_model(m)  # raises InputError naming the valid models
        if len(image_size) != 2 or min(image_size) < 8:
            raise InputError(f"image_size must be (height, width) >= 8 px, got {image_size!r}")
        self.seed = int(seed)
        self.fixed_rig = fixed_rig  # every view through this rig (image_size then its camera's), as a drive's frames
        if fixed_rig is not None:  # share one extrinsic; None draws a random rig per sample
            image_size = (fixed_rig.camera.height, fixed_rig.camera.width)
        self.height, self.width = int(image_size[0]), int(image_size[1])
        self.views_per_scene = int(views_per_scene)
        self.num_samples = int(num_samples)
        self.hfov_deg, self.distortion = hfov_deg, tuple(distortion)
        self.column_scale, self.return_depth, self.nthreads = column_scale, return_depth, nthreads
        self.motion_distortion = motion_distortion
        self._cache: OrderedDict[int, tuple[World, SimScene]] = OrderedDict()
        self._cache_n = cache_scenes
        # intrinsics come from a pool of this many per scene: undistorting every pixel of a new plumb_bob
        # camera costs ~30 ms, more than rendering; None draws new intrinsics for every view
        self.cameras_per_scene = cameras_per_scene
        self.scene_build_s = 0.0  # total time spent building scenes (benchmarks report the share)

    def __len__(self) -> int:
        return self.num_samples

    def scene(self, scene_index: int) -> tuple[World, SimScene]:
        """The world and its ray-casting scene for a scene index (cached, least recently used dropped)."""
        if scene_index in self._cache:
            self._cache.move_to_end(scene_index)
            return self._cache[scene_index]
        t0 = time.perf_counter()
        world = make_world(int(np.random.SeedSequence([self.seed, scene_index]).generate_state(1)[0]))
        out = (world, SimScene(world.mesh_at(0.0), self.nthreads))
        self._cache[scene_index] = out
        self.scene_build_s += time.perf_counter() - t0
        while len(self._cache) > self._cache_n:
            self._cache.popitem(last=False)
        return out

    def rig(self, index: int) -> Rig:
        """The rig of sample ``index`` (LiDAR model and mount, camera pose and intrinsics)."""
        if self.fixed_rig is not None:
            return self.fixed_rig
        cam = None
        if self.cameras_per_scene:
            k = (index // self.views_per_scene, index % self.cameras_per_scene)
            cam = random_camera(np.random.default_rng([self.seed, *k, 4]), self.width, self.height, self.hfov_deg,
                                self.distortion)
        rng = np.random.default_rng([self.seed, index, 1])
        return random_rig(rng, self.width, self.height, self.lidar_models, self.hfov_deg, self.distortion, cam)

    def sample(self, index: int) -> dict:
        """One sample, deterministic per (seed, index)."""
        if index < 0:
            raise InputError(f"sample index must be >= 0, got {index}")
        world, scene = self.scene(index // self.views_per_scene)
        rng = np.random.default_rng([self.seed, index, 2])
        rig = self.rig(index)
        T_wv = random_vehicle_pose(world, rng)
        model = get_lidar_model(rig.lidar_model, self.column_scale)
        pose_at = None
        if self.motion_distortion:  # ego moving at 0-15 m/s, turning up to 20 deg/s; the image is at t = 0
            v, w = rng.uniform(0.0, 15.0), np.deg2rad(rng.uniform(-20.0, 20.0))
            T_vl = rig.T_vehicle_lidar

            def pose_at(ts: np.ndarray) -> np.ndarray:
                tc = ts - model.period_s / 2  # sweep centred on the camera exposure
                T = np.tile(np.eye(4), (len(ts), 1, 1))
                c, s_ = np.cos(w * tc), np.sin(w * tc)
                T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s_, s_, c
                T[:, 0, 3] = v * tc
                return T_wv @ T @ T_vl
        scan = render_lidar(scene, model, T_wv @ rig.T_vehicle_lidar, rng, pose_at=pose_at, sweep_index=index)
        radiance, depth = render_radiance(scene, rig.camera, T_wv @ rig.T_vehicle_cam, random_lighting(rng))
        image = develop(radiance, random_imaging(rng), rng, meter_mask=np.isfinite(depth))
        out = {"image": image, "xyz": scan.xyz, "intensity": scan.intensity, "K": rig.camera.K.copy(),
               "D": rig.camera.D.copy(), "distortion_model": rig.camera.distortion_model,
               "T_cam_lidar": rig.T_cam_lidar, "time_s": scan.time_s - np.float32(model.period_s / 2), "ring": scan.ring,
               "lidar_model": rig.lidar_model, "camera": rig.camera, "scene": index // self.views_per_scene,
               "T_world_lidar": T_wv @ rig.T_vehicle_lidar}
        if self.return_depth:
            out["depth"] = depth.astype(np.float32)
        return out


__all__ = ["SimSampler", "random_vehicle_pose"]
