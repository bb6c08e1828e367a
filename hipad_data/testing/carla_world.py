"""CARLA's conventions for the synthetic Bench2Drive generator, written from CARLA's documentation.

They are written here on purpose, and not imported from ``converters/bench2drive``: the generator must encode the
source independently, or a test of the converter against the generator only compares the converter with itself.
What CARLA documents (Python API ``carla.Rotation`` / ``carla.Transform``, the Unreal coordinate system, the
IMU sensor):

- The world and every actor's own frame are left-handed: x forward, y right, z up (Unreal Engine), in metres.
- ``carla.Rotation(pitch, yaw, roll)`` in degrees: **yaw** about z, positive turns x towards +y (clockwise seen
  from above); **pitch** about y, positive raises the nose (x towards +z); **roll** about x, positive lowers the
  right side (y towards -z). Unreal applies roll first, then pitch, then yaw, about the actor's own axes
  (``FRotator`` -> ``FRotationMatrix``), so ``world_from_actor = Yaw @ Pitch @ Roll``, and
  ``Transform.get_matrix()`` is that rotation with the location as its last column. Bench2Drive stores rotations
  as ``[pitch, roll, yaw]`` (``tools/data_collect.py``), not in the constructor's order.
- An image's optical frame is x right, y down, z forward (the pinhole model: K maps (x / z, y / z) to pixels);
  a camera actor's own axes are Unreal's (x forward, y right, z up).
- IMU (``carla.IMUMeasurement``): the accelerometer in m/s^2 in the sensor's frame with gravity included (+9.81
  along world up, then rotated into the sensor frame); the gyroscope in **rad/s** in the sensor's frame; the
  compass in radians, clockwise from north = world -y.

Each elemental rotation below is built from where it sends the axes (the sentences above), not typed as a matrix.
The truth of the synthetic scenes is built in the right-handed frame (x forward, y left, z up) from geometry
(``attitude_on_plane``), and :func:`carla_angles` checks that the two descriptions agree.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
GRAVITY_MPS2 = 9.81


def _from_axis_images(x_img: list[float], y_img: list[float], z_img: list[float]) -> F64:
    """The rotation whose columns are the images of the x, y and z axes."""
    return np.array([x_img, y_img, z_img], dtype=np.float64).T


def yaw_lh(deg: float) -> F64:
    """CARLA's rotation (3, 3) for a yaw of ``deg`` degrees in its left-handed frame (x forward turns to +y)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return _from_axis_images([c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0])  # x -> +y for positive yaw


def pitch_lh(deg: float) -> F64:
    """CARLA's rotation (3, 3) for a pitch of ``deg`` degrees in its left-handed frame (nose up for positive pitch)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return _from_axis_images([c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c])  # nose (x) up for positive pitch


def roll_lh(deg: float) -> F64:
    """CARLA's rotation (3, 3) for a roll of ``deg`` degrees in its left-handed frame (right side down for a
    positive roll)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return _from_axis_images([1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c])  # right side (y) down for positive roll


def actor_matrix(location: F64 | list[float], pitch_deg: float, yaw_deg: float, roll_deg: float) -> F64:
    """``carla.Transform(Location(*location), Rotation(pitch, yaw, roll)).get_matrix()``: world_from_actor, left-
    handed, roll applied first, then pitch, then yaw."""
    m = np.eye(4)
    m[:3, :3] = yaw_lh(yaw_deg) @ pitch_lh(pitch_deg) @ roll_lh(roll_deg)
    m[:3, 3] = np.asarray(location, dtype=np.float64)
    return m


def mirror_y(v: F64) -> F64:
    """Coordinates of the same physical vector(s) in the other-handed frame (y right <-> y left)."""
    return np.asarray(np.asarray(v, dtype=np.float64) * np.array([1.0, -1.0, 1.0]))


def optical_axes_in_body_rh() -> F64:
    """Columns: the optical frame's x (right), y (down) and z (forward) in a right-handed camera body frame
    (x forward, y left, z up)."""
    return _from_axis_images([0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0])


def attitude_on_plane(heading_rad: float, gradient: tuple[float, float]) -> F64:
    """Right-handed world_from_body rotation of a body standing on the plane z = gx x + gy y with its forward axis
    pointing along ``heading_rad`` (seen from above): columns forward, left, up (the plane's normal)."""
    gx, gy = gradient
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    up = np.array([-gx, -gy, 1.0]) / math.sqrt(gx * gx + gy * gy + 1.0)
    fwd = np.array([c, s, gx * c + gy * s])  # climbs the plane's slope along the heading
    fwd /= np.linalg.norm(fwd)
    return np.stack([fwd, np.cross(up, fwd), up], axis=1)


def carla_angles(world_from_body_rh: F64) -> tuple[float, float, float]:
    """(pitch, yaw, roll) in degrees of the physical attitude ``world_from_body_rh`` (right-handed columns forward,
    left, up), read from the sentences of the module docstring: the forward axis has heading -yaw (clockwise) and
    elevation pitch; the right axis drops by cos(pitch) sin(roll). Checked by rebuilding the left-handed actor
    matrix and comparing its axes with the mirrored physical axes."""
    fwd, left, up = world_from_body_rh[:, 0], world_from_body_rh[:, 1], world_from_body_rh[:, 2]
    pitch = math.asin(float(fwd[2]))
    yaw = -math.atan2(float(fwd[1]), float(fwd[0]))
    roll = math.asin(float(left[2]) / math.cos(pitch))  # right = -left; its z is -cos(pitch) sin(roll)
    if up[2] < 0:  # past 90 degrees of roll (not used by the generator)
        raise ValueError("upside-down attitude")
    angles = (math.degrees(pitch), math.degrees(yaw), math.degrees(roll))
    lh = actor_matrix([0.0, 0.0, 0.0], *angles)[:3, :3]
    want = np.stack([mirror_y(fwd), mirror_y(-left), mirror_y(up)], axis=1)  # LH axes: forward, right, up
    if not np.allclose(lh, want, atol=1e-12):
        raise ValueError("the CARLA angles do not rebuild the attitude")
    return angles
