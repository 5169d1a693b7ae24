"""The ego vehicle's own body in the camera's view: a hood under a forward camera, a boot lid under a rear one,
a door sill under a side one (``simulate_drive(ego_body=...)``).

Real cameras on cars see part of the car: nuScenes' back camera its boot lid, a windshield camera its hood.
That part is rigid with the camera, so it sits in the same pixels in every image while the street moves past,
and it hides the street the LiDAR (on the roof, above it) still measures there. The body is built in the
camera's own body frame (x along the optical axis, y left, z up, origin at the camera; calib.sim.rig.camera_pose)
as a slab ``drop_m`` below the camera whose near edge is curved like a bonnet's, sized so that it fills
``cover`` of the image height at the image's centre column, and rendered from that frame: exact under a
rolling shutter too (every row sees it where it is, whatever the car did during the readout). The LiDAR does
not see it in the simulator (a real one may measure the ego's roof or bonnet within a metre or two; calib
ignores returns nearer than 2.5 m when it registers scans and finds depth edges).
"""

from __future__ import annotations

import numpy as np

from calib.geometry.camera import pixel_rays
from calib.geometry.se3 import T_OPTICAL_FROM_BODY, make_T
from calib.sim.meshes import MeshBuilder
from calib.sim.render import Lighting, SimScene, render_radiance
from calib.types import CameraModel

EGO_BODIES = ("none", "hood")
DROP_M = 0.45  # the body's top this far below the camera (a windshield camera over its bonnet)
COVER = 0.14  # of the image height, at the centre column
CURVE_M = 0.35  # how far the bonnet's edge falls back at its sides (1 m from the axis), a bonnet's crown
WIDTH_M = 1.8
SLICES = 60  # boxes across the width: the edge's curve in steps of 3 cm
PAINT = ((0.55, 0.57, 0.6), 0.35)  # (tint, reflectivity): a silver-grey car


def hood_mesh(camera: CameraModel, cover: float = COVER, drop_m: float = DROP_M) -> MeshBuilder:
    """The body in the camera's body frame: its near edge where the camera's rays ``cover`` of the image height
    up from the bottom (at the centre column) meet the plane ``drop_m`` below the camera."""
    row = camera.height * (1.0 - cover)
    ray = pixel_rays(np.array([[camera.K[0, 2], row]]), camera)[0]  # optical frame
    d = T_OPTICAL_FROM_BODY[:3, :3].T @ ray  # body frame: x forward, z up
    if d[2] >= -1e-3:
        raise ValueError(f"the camera's row {row:.0f} looks level or up: no body below it to see")
    reach = drop_m * np.hypot(d[0], d[1]) / -d[2]  # horizontal distance to the edge at the centre
    m = MeshBuilder()
    tint, refl = PAINT
    ys = np.linspace(-WIDTH_M / 2, WIDTH_M / 2, SLICES + 1)
    for y0, y1 in zip(ys[:-1], ys[1:]):
        yc = (y0 + y1) / 2
        edge = reach - CURVE_M * (2 * yc / WIDTH_M) ** 2  # crowned: the edge falls back towards the sides
        near = 0.05  # the slab runs from just ahead of the camera to its edge, 20 cm thick
        m.box(((near + edge) / 2, yc, -drop_m - 0.1), (edge - near, y1 - y0 + 1e-3, 0.2), "car_paint", tint=tint,
              refl=refl)
    return m


def composite_body(radiance: np.ndarray, depth: np.ndarray, body: SimScene, camera: CameraModel,
                   T_world_cam: np.ndarray, light: Lighting) -> tuple[np.ndarray, np.ndarray]:
    """The world's render with the body drawn over it where the body is nearer. ``T_world_cam`` (4, 4) or one
    per row: the sun's direction in the camera's body frame comes from the middle row's pose."""
    T_wc = T_world_cam if T_world_cam.ndim == 2 else T_world_cam[len(T_world_cam) // 2]
    T_body_optical = make_T(T_OPTICAL_FROM_BODY[:3, :3].T, np.zeros(3))
    R_world_body = T_wc[:3, :3] @ T_OPTICAL_FROM_BODY[:3, :3]
    lit = Lighting(R_world_body.T @ light.sun_dir, light.sun_rgb, light.sky_rgb, light.horizon_rgb, light.haze_m,
                   light.shadows)
    rad_b, depth_b = render_radiance(body, camera, T_body_optical, lit)
    near = depth_b < depth
    out_r, out_d = radiance.copy(), depth.copy()
    out_r[near], out_d[near] = rad_b[near], depth_b[near]
    return out_r, out_d


__all__ = ["EGO_BODIES", "composite_body", "hood_mesh"]
