"""Small, allocation-light rigid-body helpers (NumPy).

Conventions used across the package:

* quaternions are ``(x, y, z, w)`` (the SPEC section 9 file order), unit norm;
* a pose is a 4x4 homogeneous matrix ``T_a_b`` mapping coordinates in frame b to frame a;
* rotation vectors (``log`` of a rotation) are in radians.
"""

from __future__ import annotations

import math

import numpy as np

from qp_bimanual.jit import kernel

_EPS = 1e-12


def quat_to_matrix(q: np.ndarray | list[float]) -> np.ndarray:
    """Rotation matrix of the unit quaternion (x, y, z, w)."""
    x, y, z, w = q.tolist() if isinstance(q, np.ndarray) else q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array(
        [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
        ]
    )


def pose_from_floats(p: list[float], q: list[float], scale: float = 1.0) -> np.ndarray:
    """4x4 pose [R(q), scale·p; 0, 1] from Python floats (one array allocation: this is
    on the per-tick path, where each NumPy call costs about a microsecond)."""
    x, y, z, w = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array(
        [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy), scale * p[0]],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx), scale * p[1]],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy), scale * p[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


@kernel
def pose_errors(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error [m] and rotation angle [rad] between each pair of poses (k, 4, 4):
    |p_a − p_b| and acos((trace(R_aᵀ R_b) − 1) / 2), trace(R_aᵀ R_b) = Σ_ij R_a,ij R_b,ij."""
    k = T_a.shape[0]
    position, angle = np.empty(k), np.empty(k)
    for i in range(k):
        dx = T_a[i, 0, 3] - T_b[i, 0, 3]
        dy = T_a[i, 1, 3] - T_b[i, 1, 3]
        dz = T_a[i, 2, 3] - T_b[i, 2, 3]
        position[i] = math.sqrt(dx * dx + dy * dy + dz * dz)
        trace = 0.0
        for r in range(3):
            for c in range(3):
                trace += T_a[i, r, c] * T_b[i, r, c]
        angle[i] = math.acos(max(-1.0, min(1.0, 0.5 * (trace - 1.0))))
    return position, angle


@kernel
def mapped_pose(
    A: np.ndarray, p: np.ndarray, q: np.ndarray, scale: float, B: np.ndarray, out: np.ndarray
) -> None:
    """``out`` (4, 4) ← A · [R(q), scale·p; 0, 1] · B, A and B (4, 4) poses, q (x, y, z,
    w) a unit quaternion (the per-tick hand → world map of the retargeter)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    T = np.empty((4, 4))
    T[0, 0], T[0, 1], T[0, 2] = (
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
    )
    T[1, 0], T[1, 1], T[1, 2] = (
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
    )
    T[2, 0], T[2, 1], T[2, 2] = (
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
    for r in range(3):
        T[r, 3] = scale * p[r]
        T[3, r] = 0.0
    T[3, 3] = 1.0
    AT = np.zeros((4, 4))
    for r in range(4):
        for m in range(4):
            a = A[r, m]
            for c in range(4):
                AT[r, c] += a * T[m, c]
    for r in range(4):
        for c in range(4):
            total = 0.0
            for m in range(4):
                total += AT[r, m] * B[m, c]
            out[r, c] = total


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = np.array(
            [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
        )
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2.0
        q = np.array(
            [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
        )
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2.0
        q = np.array(
            [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
        )
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2.0
        q = np.array(
            [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
        )
    if q[3] < 0.0:
        q = -q
    return q / np.linalg.norm(q)


def cross3(a: list[float], b: list[float]) -> list[float]:
    """a × b for 3-vectors as Python floats (np.cross costs ~20 µs a call)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector ω (rad) with exp([ω]×) = R, ‖ω‖ ∈ [0, π]."""
    cos_angle = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    angle = math.acos(cos_angle)
    if angle < 1e-7:
        return 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle > math.pi - 1e-6:
        # Near π the antisymmetric part vanishes; recover the axis from the symmetric part.
        q = matrix_to_quat(R)
        axis = q[:3] / max(np.linalg.norm(q[:3]), _EPS)
        return axis * angle
    factor = angle / (2.0 * math.sin(angle))
    return factor * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


def rotation_angle(R: np.ndarray) -> float:
    """Angle (rad) of the rotation R, in [0, π]."""
    return math.acos(max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0))))


def make_pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """4x4 homogeneous matrix from rotation R (3x3) and translation p (m)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def pose_from_pos_quat(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """4x4 pose from position (m) and unit quaternion (x, y, z, w)."""
    return make_pose(quat_to_matrix(q), p)


def pose_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform."""
    R = T[:3, :3]
    Ti = np.eye(4)
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ T[:3, 3]
    return Ti


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Position error (m) and rotation angle (rad) between two poses."""
    dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    return dp, rotation_angle(T_a[:3, :3].T @ T_b[:3, :3])


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (URDF convention), angles in rad."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_to_matrix` (roll, pitch, yaw in rad)."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:
        return np.array([math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0])
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def axis_angle_to_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula: rotation of ``angle`` rad about the unit ``axis``."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def pose_between(T_a: np.ndarray, T_b: np.ndarray, s: float) -> np.ndarray:
    """The pose a fraction ``s`` ∈ [0, 1] of the way from T_a to T_b (4x4): position
    (1 − s) p_a + s p_b, rotation R_a exp(s log(R_aᵀ R_b)) (the geodesic)."""
    omega = s * rotation_log(T_a[:3, :3].T @ T_b[:3, :3])
    angle = float(np.linalg.norm(omega))
    R = T_a[:3, :3] if angle < 1e-12 else T_a[:3, :3] @ axis_angle_to_matrix(omega, angle)
    return make_pose(R, (1.0 - s) * T_a[:3, 3] + s * T_b[:3, 3])


# -- batched unit quaternions (..., 4), (x, y, z, w) --------------------------------------
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (..., 4) quaternion arrays (x, y, z, w)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """q⁻¹ of unit quaternions (..., 4)."""
    out = np.array(q, dtype=float)
    out[..., :3] *= -1.0
    return out


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) [rad] of unit quaternions (..., 4), shorter arc (q and −q
    give the same result; ‖ω‖ ≤ π)."""
    q = np.asarray(q, dtype=float)
    v, w = q[..., :3], q[..., 3]
    sign = np.where(w < 0.0, -1.0, 1.0)
    v, w = v * sign[..., None], w * sign
    n = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(n, w)
    # ω = angle · v/‖v‖; near zero angle/‖v‖ → 2 (its limit), without dividing by ~0
    scale = np.where(n > 1e-12, angle / np.maximum(n, 1e-300), 2.0)
    return v * scale[..., None]


def quat_exp(omega: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors (..., 3) [rad]."""
    omega = np.asarray(omega, dtype=float)
    angle = np.linalg.norm(omega, axis=-1)
    half = 0.5 * angle
    # sin(θ/2)/θ → 1/2 as θ → 0
    scale = np.where(angle > 1e-12, np.sin(half) / np.maximum(angle, 1e-300), 0.5)
    return np.concatenate([omega * scale[..., None], np.cos(half)[..., None]], axis=-1)


def quat_angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle [rad] of a⁻¹ ⊗ b, i.e. ‖log(a⁻¹ b)‖ ∈ [0, π], for (..., 4) arrays.

    2·atan2(‖v‖, |w|) of the relative quaternion: accurate for tiny angles, where
    2·acos(|a·b|) loses half the digits."""
    rel = quat_multiply(quat_conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3]))
