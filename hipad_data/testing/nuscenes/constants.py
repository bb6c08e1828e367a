"""Facts of the nuScenes format the generator writes (names, sensors, calibrations close to the real rig)."""

from __future__ import annotations

import numpy as np

LOCATIONS = ("singapore-onenorth", "boston-seaport", "singapore-queenstown", "singapore-hollandvillage")

#: All 23 nuScenes categories with (w, l, h) typical sizes and a coarse motion class.
CATEGORIES: dict[str, tuple[tuple[float, float, float], str]] = {
    "animal": ((0.4, 0.8, 0.6), "ped"),
    "human.pedestrian.adult": ((0.7, 0.7, 1.75), "ped"),
    "human.pedestrian.child": ((0.5, 0.5, 1.2), "ped"),
    "human.pedestrian.construction_worker": ((0.7, 0.7, 1.8), "ped"),
    "human.pedestrian.personal_mobility": ((0.6, 1.2, 1.7), "ped"),
    "human.pedestrian.police_officer": ((0.7, 0.7, 1.8), "ped"),
    "human.pedestrian.stroller": ((0.6, 1.0, 1.1), "ped"),
    "human.pedestrian.wheelchair": ((0.8, 1.1, 1.3), "ped"),
    "movable_object.barrier": ((2.5, 0.5, 1.0), "static"),
    "movable_object.debris": ((0.5, 0.6, 0.3), "static"),
    "movable_object.pushable_pullable": ((0.6, 0.7, 1.0), "static"),
    "movable_object.trafficcone": ((0.4, 0.4, 1.0), "static"),
    "static_object.bicycle_rack": ((2.0, 5.0, 1.2), "static"),
    "vehicle.bicycle": ((0.6, 1.7, 1.3), "cycle"),
    "vehicle.bus.bendy": ((3.0, 17.0, 3.5), "vehicle"),
    "vehicle.bus.rigid": ((2.9, 11.0, 3.5), "vehicle"),
    "vehicle.car": ((1.95, 4.6, 1.7), "vehicle"),
    "vehicle.construction": ((2.8, 6.5, 3.2), "vehicle"),
    "vehicle.emergency.ambulance": ((2.3, 6.0, 2.6), "vehicle"),
    "vehicle.emergency.police": ((2.0, 5.0, 1.8), "vehicle"),
    "vehicle.motorcycle": ((0.8, 2.1, 1.5), "cycle"),
    "vehicle.trailer": ((2.9, 12.0, 3.9), "vehicle"),
    "vehicle.truck": ((2.6, 7.5, 3.0), "vehicle"),
}
ATTRIBUTES = ("vehicle.moving", "vehicle.stopped", "vehicle.parked", "cycle.with_rider", "cycle.without_rider",
              "pedestrian.sitting_lying_down", "pedestrian.standing", "pedestrian.moving")
VISIBILITY = (("1", "v0-40"), ("2", "v40-60"), ("3", "v60-80"), ("4", "v80-100"))

CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT")
RADARS = ("RADAR_FRONT", "RADAR_FRONT_LEFT", "RADAR_FRONT_RIGHT", "RADAR_BACK_LEFT", "RADAR_BACK_RIGHT")
#: (translation in the ego frame, yaw of the optical axis from ego x) per camera; the real rig, rounded.
CAMERA_MOUNTS: dict[str, tuple[tuple[float, float, float], float]] = {
    "CAM_FRONT": ((1.70, 0.016, 1.51), 0.0),
    "CAM_FRONT_RIGHT": ((1.55, -0.49, 1.50), np.deg2rad(-55.0)),
    "CAM_BACK_RIGHT": ((1.03, -0.48, 1.56), np.deg2rad(-110.0)),
    "CAM_BACK": ((0.03, 0.0, 1.57), np.pi),
    "CAM_BACK_LEFT": ((1.04, 0.48, 1.57), np.deg2rad(110.0)),
    "CAM_FRONT_LEFT": ((1.52, 0.49, 1.51), np.deg2rad(55.0)),
}
RADAR_MOUNTS: dict[str, tuple[tuple[float, float, float], float]] = {
    "RADAR_FRONT": ((3.41, 0.0, 0.5), 0.0),
    "RADAR_FRONT_LEFT": ((2.42, 0.80, 0.5), np.deg2rad(90.0)),
    "RADAR_FRONT_RIGHT": ((2.42, -0.80, 0.5), np.deg2rad(-90.0)),
    "RADAR_BACK_LEFT": ((-0.56, 0.62, 0.5), np.deg2rad(180.0)),
    "RADAR_BACK_RIGHT": ((-0.56, -0.62, 0.5), np.deg2rad(180.0)),
}
LIDAR_MOUNT = ((0.943713, 0.0, 1.84023), np.deg2rad(-90.0))
IMAGE_SIZE = (1600, 900)
#: Mean offset of each camera's keyframe exposure from the LIDAR_TOP keyframe (the lidar sweeps across them).
CAMERA_OFFSET_US = {"CAM_FRONT": -35_000, "CAM_FRONT_RIGHT": -27_000, "CAM_BACK_RIGHT": -8_000,
                    "CAM_BACK": 15_000, "CAM_BACK_LEFT": 32_000, "CAM_FRONT_LEFT": -43_000}
