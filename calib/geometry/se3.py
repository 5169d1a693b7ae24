"""SE(3) and SO(3) in numpy: compose, invert, exp/log, quaternions (xyzw), URDF rpy.

``T_a_b`` maps points from frame b into frame a. Tangent vectors are ordered rotation first:
``xi = [w (3), v (3)]``, the order of every covariance in calib.
"""

from __future__ import annotations

import numpy as np

from calib.errors import GeometryError

_EPS = 1e-12


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 transform from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (exact, no matrix inversion)."""
    R = T[:3, :3]
    return make_T(R.T, -R.T @ T[:3, 3])


def compose(*Ts: np.ndarray) -> np.ndarray:
    """T_0 @ T_1 @ ... (left to right)."""
    out = np.eye(4)
    for T in Ts:
        out = out @ T
    return out


def transform_points(T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Apply T to (N, 3) points; returns (N, 3) in the dtype of the input (float64 for ints)."""
    xyz = np.asarray(xyz)
    dtype = xyz.dtype if np.issubdtype(xyz.dtype, np.floating) else np.float64
    out = xyz.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    return out.astype(dtype, copy=False)


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix of a 3-vector: hat(w) @ x = w x x."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vector (3,) in radians -> (3, 3)."""
    w = np.asarray(w, dtype=np.float64).reshape(3)
    theta = np.linalg.norm(w)
    W = hat(w)
    if theta < 1e-8:
        return np.eye(3) + W + 0.5 * W @ W
    return np.eye(3) + np.sin(theta) / theta * W + (1 - np.cos(theta)) / theta**2 * W @ W


def so3_log(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> rotation vector (3,), angle in [0, pi]. Stable near 0 and pi."""
    R = np.asarray(R, dtype=np.float64)
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    if theta < 1e-6:
        return 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if np.pi - theta < 1e-4:
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
        B = (R + np.eye(3)) / 2.0
        axis = np.sqrt(np.clip(np.diag(B), 0.0, None))
        k = int(np.argmax(axis))
        axis[k] = np.sqrt(B[k, k])
        for j in range(3):
            if j != k:
                axis[j] = B[k, j] / axis[k]
        axis /= np.linalg.norm(axis)
        # resolve the sign with the (small) antisymmetric part
        v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        if v @ axis < 0:
            axis = -axis
        return axis * theta
    return theta / (2.0 * np.sin(theta)) * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


def _left_jacobian(w: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(w)
    W = hat(w)
    if theta < 1e-8:
        return np.eye(3) + 0.5 * W
    return (
        np.eye(3)
        + (1 - np.cos(theta)) / theta**2 * W
        + (theta - np.sin(theta)) / theta**3 * W @ W
    )


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Exponential map of se(3); xi = [w, v] (rotation first)."""
    xi = np.asarray(xi, dtype=np.float64).reshape(6)
    w, v = xi[:3], xi[3:]
    return make_T(so3_exp(w), _left_jacobian(w) @ v)


def se3_log(T: np.ndarray) -> np.ndarray:
    """Logarithm of SE(3) -> xi = [w, v]."""
    w = so3_log(T[:3, :3])
    v = np.linalg.solve(_left_jacobian(w), T[:3, 3])
    return np.concatenate([w, v])


def perturb(T: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Decoupled left perturbation: R' = exp(w) R, t' = t + v, delta = [w, v].

    This is the tangent space of calib's covariances and of the refinement bounds: the rotation part
    turns about the camera origin and the translation part moves it, independently.
    """
    delta = np.asarray(delta, dtype=np.float64).reshape(6)
    return make_T(so3_exp(delta[:3]) @ T[:3, :3], T[:3, 3] + delta[3:])


def delta_between(T_ref: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The decoupled delta with ``perturb(T_ref, delta) == T``."""
    return np.concatenate([so3_log(T[:3, :3] @ T_ref[:3, :3].T), T[:3, 3] - T_ref[:3, 3]])


def delta_size(delta: np.ndarray) -> tuple[float, float]:
    """(degrees, metres): the rotation angle and the translation length of a perturb() delta."""
    delta = np.asarray(delta, dtype=np.float64).reshape(6)
    return float(np.degrees(np.linalg.norm(delta[:3]))), float(np.linalg.norm(delta[3:]))


def deviation(T_ref: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """(degrees, metres) between two extrinsics in the decoupled tangent space."""
    return delta_size(delta_between(T_ref, T))


def quat_xyzw_from_R(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> unit quaternion (x, y, z, w) with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = np.array([0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s])
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = np.array([(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s])
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = np.array([(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s])
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def R_from_quat_xyzw(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> (3, 3). Normalizes; raises GeometryError on a zero quaternion."""
    q = np.asarray(q, dtype=np.float64).reshape(4)
    n = np.linalg.norm(q)
    if n < _EPS:
        raise GeometryError("quaternion has zero norm: give x y z w of a unit quaternion")
    x, y, z, w = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def R_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF convention: fixed axes X, Y, Z, i.e. R = Rz(yaw) @ Ry(pitch) @ Rx(roll). Radians."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def rpy_from_R(R: np.ndarray) -> np.ndarray:
    """Inverse of R_from_rpy: (roll, pitch, yaw) in radians, pitch in [-pi/2, pi/2]."""
    R = np.asarray(R, dtype=np.float64)
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    if abs(np.cos(pitch)) > 1e-9:
        roll = np.arctan2(R[2, 1], R[2, 2])
        yaw = np.arctan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = np.arctan2(-R[0, 1], R[1, 1])
    return np.array([roll, pitch, yaw])


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """Closest rotation (Frobenius) to a 3x3 matrix, via SVD with det = +1."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def optical_axis_yaw(T_cam_lidar: np.ndarray) -> float:
    """Heading (rad, atan2(y, x)) of the camera's optical axis (camera z) in the LiDAR frame: R^T e_z."""
    z = np.asarray(T_cam_lidar, np.float64)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    return float(np.arctan2(z[1], z[0]))


def is_rigid(T: np.ndarray, tol: float = 1e-4) -> bool:
    """True when T is a finite 4x4 with an orthonormal, det +1 rotation and a [0 0 0 1] last row."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return (
        np.allclose(R @ R.T, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1.0) < tol
        and np.allclose(T[3], [0, 0, 0, 1], atol=tol)
    )


def check_rigid(T: np.ndarray, what: str = "transform", tol: float = 1e-4) -> np.ndarray:
    """Return T as float64 (4, 4) or raise GeometryError naming ``what``."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise GeometryError(f"{what} must be a 4x4 matrix, got shape {T.shape}")
    if not is_rigid(T, tol):
        R = T[:3, :3]
        raise GeometryError(
            f"{what} is not a rigid transform (|R R^T - I| = {np.abs(R @ R.T - np.eye(3)).max():.2g}, "
            f"det R = {np.linalg.det(R):.4f}): give an orthonormal rotation with det +1"
        )
    return T


def random_rotation(rng: np.random.Generator, max_angle_rad: float = np.pi) -> np.ndarray:
    """Rotation about a uniform random axis by an angle uniform in [0, max_angle_rad]."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return so3_exp(axis * rng.uniform(0.0, max_angle_rad))


# Camera body frame (x forward, y left, z up; ROS camera_link) -> optical frame (x right, y down, z fwd).
# Its inverse is URDF rpy (-pi/2, 0, -pi/2) of the optical link under camera_link.
R_OPTICAL_FROM_BODY = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
T_OPTICAL_FROM_BODY = make_T(R_OPTICAL_FROM_BODY, np.zeros(3))

# Canonical start when there is no prior: a LiDAR with x forward and z up, a camera looking forward
# from the same origin. Every calib-global sample is a large perturbation of something like this.
T_CAM_LIDAR_FORWARD = T_OPTICAL_FROM_BODY.copy()
