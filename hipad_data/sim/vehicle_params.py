"""Vehicle footprints and the ego box as corner polygons (reference/simulation.md 1.2 and 2.3).

Poses are (x, y, heading) of a reference point (the rear axle for NAVSIM's Pacifica, the vehicle centre for
Bench2Drive's MKZ) in a right-handed world frame, metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class VehicleParameters:
    """A rectangular footprint around a reference point.

    front_m / rear_m: reference point -> front / rear bumper (metres, rear_m > 0 means behind it).
    half_width_m: half of the box width. wheelbase_m: for the kinematic bicycle.
    """

    front_m: float
    rear_m: float
    half_width_m: float
    wheelbase_m: float

    @property
    def length_m(self) -> float:
        """Full box length (metres)."""
        return self.front_m + self.rear_m

    @property
    def center_offset_m(self) -> float:
        """Reference point -> box centre along the heading (metres)."""
        return (self.front_m - self.rear_m) / 2.0


#: nuPlan's Chrysler Pacifica (``get_pacifica_parameters``), the vehicle of every NAVSIM scene; rear-axle reference.
PACIFICA = VehicleParameters(front_m=4.049, rear_m=1.127, half_width_m=1.1485, wheelbase_m=3.089)
#: Bench2Drive's Lincoln MKZ 2020 (carla_garage half extents 2.4508 x 1.0642), centre reference; the wheelbase is
#: the effective 1.327 m of the World-on-Rails steering fit (an assumption, see the README).
MKZ_2020 = VehicleParameters(front_m=2.4508, rear_m=2.4508, half_width_m=1.0642, wheelbase_m=1.327058)
#: nuScenes ego for log replay: 4.084 x 1.85 m with the centre 0.5 m ahead of the rear axle (as the open-loop
#: collision metric); rear-axle reference.
NUSCENES_EGO = VehicleParameters(front_m=2.542, rear_m=1.542, half_width_m=0.925, wheelbase_m=2.588)


def box_corners(pose: F64, front_m: F64 | float, rear_m: F64 | float, half_width_m: F64 | float) -> F64:
    """Corners of oriented boxes.

    pose: (..., 3) x, y, heading of the reference point. front_m, rear_m, half_width_m: scalars or broadcastable
    to pose[..., 0]. Returns (..., 4, 2): front-left, front-right, rear-right, rear-left (counter-clockwise order
    reversed: FL, FR, RR, RL is clockwise in a y-left frame).
    """
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    f = np.asarray(front_m, float)
    r = -np.asarray(rear_m, float)
    w = np.asarray(half_width_m, float)
    lon = np.stack(np.broadcast_arrays(f, f, r, r), axis=-1)
    lat = np.stack(np.broadcast_arrays(w, -w, -w, w), axis=-1)
    x = pose[..., 0, None] + lon * c[..., None] - lat * s[..., None]
    y = pose[..., 1, None] + lon * s[..., None] + lat * c[..., None]
    return np.stack([x, y], axis=-1)


def vehicle_corners(pose: F64, vehicle: VehicleParameters) -> F64:
    """(..., 4, 2) corners (FL, FR, RR, RL) of ``vehicle`` at reference poses ``pose`` (..., 3)."""
    return box_corners(pose, vehicle.front_m, vehicle.rear_m, vehicle.half_width_m)


def center_boxes_corners(center_yaw: F64, length_m: F64, width_m: F64) -> F64:
    """(..., 4, 2) corners of centred boxes: center_yaw (..., 3) x, y, yaw; length_m, width_m (...) full sizes."""
    return box_corners(center_yaw, length_m / 2.0, length_m / 2.0, width_m / 2.0)
