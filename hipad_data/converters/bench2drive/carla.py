"""CARLA conventions: Unreal transforms in a left-handed world, and their right-handed equivalents.

CARLA's world is left-handed (x forward, y right, z up); rotations are (pitch, roll, yaw) in degrees and a
``Transform.get_matrix()`` maps actor coordinates (x forward, y right, z up) to the world. Mirroring y
(``S = diag(1, -1, 1)``) on both sides, ``S M S``, gives the same transform between right-handed frames
(x forward, y left, z up): yaw changes sign. Camera images use the optical frame (x right, y down, z forward).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
MIRROR = np.diag([1.0, -1.0, 1.0, 1.0])
#: Right-handed camera body (x forward, y left, z up) from the optical frame (x right, y down, z forward).
BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0],
                              [0.0, 0.0, 0.0, 1.0]])


def ue_rotations(rotation_deg: F64) -> F64:
    """(N, 3) Bench2Drive ``rotation`` values, [pitch, roll, yaw] in degrees -> (N, 3, 3) the rotation part of
    CARLA's ``Transform.get_matrix()`` (left-handed world)."""
    r = np.deg2rad(np.asarray(rotation_deg, dtype=np.float64).reshape(-1, 3))
    cp, cr, cy = np.cos(r[:, 0]), np.cos(r[:, 1]), np.cos(r[:, 2])
    sp, sr, sy = np.sin(r[:, 0]), np.sin(r[:, 1]), np.sin(r[:, 2])
    return np.stack([np.stack([cp * cy, cy * sp * sr - sy * cr, -cy * sp * cr - sy * sr], -1),
                     np.stack([sy * cp, sy * sp * sr + cy * cr, -sy * sp * cr + cy * sr], -1),
                     np.stack([sp, -cp * sr, cp * cr], -1)], -2)


def to_right_handed(m_lh: F64) -> F64:
    """A rigid transform between left-handed frames -> the same transform between the mirrored frames."""
    return np.asarray(MIRROR @ np.asarray(m_lh, dtype=np.float64) @ MIRROR)


def point_to_right_handed(p: F64) -> F64:
    """CARLA's left-handed (x forward, y right, z up) points (..., 3) to the right-handed frame (y left): y
    negated, metres."""
    return np.asarray(np.asarray(p, dtype=np.float64) * np.array([1.0, -1.0, 1.0]))


def compass_to_yaw(theta: F64 | float) -> F64:
    """CARLA compass (north = 0, clockwise) -> right-handed yaw (from +x, counter-clockwise): pi/2 - theta."""
    return np.asarray(np.pi / 2 - np.asarray(theta, dtype=np.float64))
