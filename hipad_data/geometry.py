"""Rigid transforms, quaternions (w, x, y, z) and angle helpers, vectorised over leading axes.

Conventions: quaternions are Hamilton, scalar first, as nuScenes stores them; ``a_from_b`` maps coordinates in
frame ``b`` to frame ``a``; 4x4 homogeneous matrices are row-major, acting on column vectors.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def wrap_angle(angle_rad: NDArray[np.floating] | float) -> F64:
    """Wrap angles to [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    return np.asarray((a + np.pi) % (2.0 * np.pi) - np.pi)


def quat_normalize(q: NDArray[np.floating]) -> F64:
    """(..., 4) quaternions (w, x, y, z) scaled to unit norm."""
    q = np.asarray(q, dtype=np.float64)
    return np.asarray(q / np.linalg.norm(q, axis=-1, keepdims=True))


def quat_from_yaw(yaw_rad: NDArray[np.floating] | float) -> F64:
    """(...,) yaw about +z -> (..., 4) quaternion (w, x, y, z)."""
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    out = np.zeros((*yaw.shape, 4), dtype=np.float64)
    out[..., 0] = np.cos(yaw / 2.0)
    out[..., 3] = np.sin(yaw / 2.0)
    return out


def yaw_from_quat(q: NDArray[np.floating]) -> F64:
    """(..., 4) quaternion (w, x, y, z) -> (...,) yaw in radians.

    The same formula as pyquaternion's ``yaw_pitch_roll[0]`` used by nuscenes-devkit ``quaternion_yaw`` for boxes
    whose rotation is about z only; for general rotations it is the heading of the rotated x axis.
    """
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.asarray(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def quat_to_matrix(q: NDArray[np.floating]) -> F64:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3) rotation matrices."""
    q = quat_normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty((*q.shape[:-1], 3, 3), dtype=np.float64)
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def quat_from_matrix(m: NDArray[np.floating]) -> F64:
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions (w, x, y, z) with w >= 0."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    q = np.empty((*m.shape[:-2], 4), dtype=np.float64)
    # Branch-free variant of Shepperd's method: pick the largest of the four candidate diagonals per element.
    cands = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1)
    k = np.argmax(cands, axis=-1)
    s0 = np.sqrt(np.maximum(1.0 + tr, 0.0)) * 2.0
    s1 = np.sqrt(np.maximum(1.0 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], 0.0)) * 2.0
    s2 = np.sqrt(np.maximum(1.0 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], 0.0)) * 2.0
    s3 = np.sqrt(np.maximum(1.0 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2], 0.0)) * 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        c0 = np.stack([0.25 * s0, (m[..., 2, 1] - m[..., 1, 2]) / s0, (m[..., 0, 2] - m[..., 2, 0]) / s0,
                       (m[..., 1, 0] - m[..., 0, 1]) / s0], axis=-1)
        c1 = np.stack([(m[..., 2, 1] - m[..., 1, 2]) / s1, 0.25 * s1, (m[..., 0, 1] + m[..., 1, 0]) / s1,
                       (m[..., 0, 2] + m[..., 2, 0]) / s1], axis=-1)
        c2 = np.stack([(m[..., 0, 2] - m[..., 2, 0]) / s2, (m[..., 0, 1] + m[..., 1, 0]) / s2, 0.25 * s2,
                       (m[..., 1, 2] + m[..., 2, 1]) / s2], axis=-1)
        c3 = np.stack([(m[..., 1, 0] - m[..., 0, 1]) / s3, (m[..., 0, 2] + m[..., 2, 0]) / s3,
                       (m[..., 1, 2] + m[..., 2, 1]) / s3, 0.25 * s3], axis=-1)
    allc = np.stack([c0, c1, c2, c3], axis=-2)
    q = np.take_along_axis(allc, k[..., None, None], axis=-2)[..., 0, :]
    q = np.where(q[..., :1] < 0, -q, q)
    return quat_normalize(q)


def quat_multiply(a: NDArray[np.floating], b: NDArray[np.floating]) -> F64:
    """Hamilton product a * b of (..., 4) quaternions."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out: F64 = np.stack([aw * bw - ax * bx - ay * by - az * bz,
                         aw * bx + ax * bw + ay * bz - az * by,
                         aw * by - ax * bz + ay * bw + az * bx,
                         aw * bz + ax * by - ay * bx + az * bw], axis=-1)
    return out


def quat_rotate(q: NDArray[np.floating], v: NDArray[np.floating]) -> F64:
    """Rotate (..., 3) vectors by (..., 4) quaternions."""
    return np.asarray(np.einsum("...ij,...j->...i", quat_to_matrix(q), np.asarray(v, dtype=np.float64)))


def quat_slerp(q0: NDArray[np.floating], q1: NDArray[np.floating], t: NDArray[np.floating]) -> F64:
    """Shortest-arc spherical interpolation between (..., 4) quaternions at fractions t (...,)."""
    q0 = quat_normalize(q0)
    q1 = quat_normalize(q1)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / sin_t)
        w1 = np.where(small, t, np.sin(t * theta) / sin_t)
    return quat_normalize(w0 * q0 + w1 * q1)


def matrix_from_pose(translation: NDArray[np.floating], rotation_wxyz: NDArray[np.floating]) -> F64:
    """(..., 3) translation and (..., 4) quaternion -> (..., 4, 4) homogeneous matrix."""
    t = np.asarray(translation, dtype=np.float64)
    m = np.zeros((*t.shape[:-1], 4, 4), dtype=np.float64)
    m[..., :3, :3] = quat_to_matrix(rotation_wxyz)
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def pose_from_matrix(m: NDArray[np.floating]) -> tuple[F64, F64]:
    """(..., 4, 4) -> ((..., 3) translation, (..., 4) quaternion)."""
    m = np.asarray(m, dtype=np.float64)
    return np.array(m[..., :3, 3]), quat_from_matrix(m[..., :3, :3])


def invert_rigid(m: NDArray[np.floating]) -> F64:
    """Inverse of (..., 4, 4) rigid transforms."""
    m = np.asarray(m, dtype=np.float64)
    out = np.zeros_like(m)
    r_t = np.swapaxes(m[..., :3, :3], -1, -2)
    out[..., :3, :3] = r_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", r_t, m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def transform_points(a_from_b: NDArray[np.floating], points_b: NDArray[np.floating]) -> F64:
    """Apply a (4, 4) transform to (..., 3) points."""
    m = np.asarray(a_from_b, dtype=np.float64)
    p = np.asarray(points_b, dtype=np.float64)
    return np.asarray(p @ m[:3, :3].T + m[:3, 3])


def is_rigid(m: NDArray[np.floating], atol: float = 1e-6) -> bool:
    """True when every (..., 4, 4) matrix is a proper rigid transform (orthonormal, det +1, last row 0 0 0 1)."""
    m = np.asarray(m, dtype=np.float64)
    r = m[..., :3, :3]
    eye = np.broadcast_to(np.eye(3), r.shape)
    ortho = np.allclose(np.einsum("...ji,...jk->...ik", r, r), eye, atol=atol)
    det = np.allclose(np.linalg.det(r), 1.0, atol=atol) if r.size else True
    last = np.allclose(m[..., 3, :], np.array([0.0, 0.0, 0.0, 1.0]), atol=0.0)
    return bool(ortho and det and last)
