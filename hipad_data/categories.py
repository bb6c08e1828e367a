"""The unified object taxonomy and the per-source label maps into it.

The unified classes are the ten nuScenes detection classes (the field's common denominator), plus the two
traffic-control classes that CARLA logs carry, plus ``ignore`` for everything a benchmark drops.
"""

from __future__ import annotations

DETECTION_CLASSES: tuple[str, ...] = (
    "car", "truck", "bus", "trailer", "construction_vehicle",
    "pedestrian", "motorcycle", "bicycle", "traffic_cone", "barrier",
)
TRAFFIC_CLASSES: tuple[str, ...] = ("traffic_light", "traffic_sign")
IGNORE = "ignore"
UNIFIED_CATEGORIES: frozenset[str] = frozenset((*DETECTION_CLASSES, *TRAFFIC_CLASSES, IGNORE))

#: nuScenes category -> unified class: nuscenes-devkit 1.2.0 ``eval/detection/utils.py:category_to_detection_name``
#: (every category it does not map becomes ``ignore``). All 23 v1.0 categories are listed.
NUSCENES_TO_UNIFIED: dict[str, str] = {
    "animal": IGNORE,
    "human.pedestrian.adult": "pedestrian",
    "human.pedestrian.child": "pedestrian",
    "human.pedestrian.construction_worker": "pedestrian",
    "human.pedestrian.personal_mobility": IGNORE,
    "human.pedestrian.police_officer": "pedestrian",
    "human.pedestrian.stroller": IGNORE,
    "human.pedestrian.wheelchair": IGNORE,
    "movable_object.barrier": "barrier",
    "movable_object.debris": IGNORE,
    "movable_object.pushable_pullable": IGNORE,
    "movable_object.trafficcone": "traffic_cone",
    "static_object.bicycle_rack": IGNORE,
    "vehicle.bicycle": "bicycle",
    "vehicle.bus.bendy": "bus",
    "vehicle.bus.rigid": "bus",
    "vehicle.car": "car",
    "vehicle.construction": "construction_vehicle",
    "vehicle.emergency.ambulance": IGNORE,
    "vehicle.emergency.police": IGNORE,
    "vehicle.motorcycle": "motorcycle",
    "vehicle.trailer": "trailer",
    "vehicle.truck": "truck",
}

#: Bench2Drive (CARLA) blueprint -> unified class. Vehicles not listed are cars; walkers are pedestrians.
BENCH2DRIVE_VEHICLES: dict[str, str] = {
    "vehicle.bh.crossbike": "bicycle", "vehicle.diamondback.century": "bicycle", "vehicle.gazelle.omafiets": "bicycle",
    "vehicle.harley-davidson.low_rider": "motorcycle", "vehicle.kawasaki.ninja": "motorcycle",
    "vehicle.vespa.zx125": "motorcycle", "vehicle.yamaha.yzf": "motorcycle",
    "vehicle.carlamotors.carlacola": "truck", "vehicle.carlamotors.european_hgv": "truck",
    "vehicle.carlamotors.firetruck": "truck", "vehicle.tesla.cybertruck": "truck",
    "vehicle.mitsubishi.fusorosa": "bus",
}


def bench2drive_category(box_class: str, type_id: str) -> str:
    """The unified class of a Bench2Drive box from its ``class`` and ``type_id``."""
    if box_class == "vehicle":
        if type_id.startswith("vehicle."):
            return BENCH2DRIVE_VEHICLES.get(type_id, "car")
        lowered = type_id.lower()  # static vehicles are mesh props: /Game/Carla/Static/Car/...
        for key, cls in (("bicycle", "bicycle"), ("motorcycle", "motorcycle"), ("truck", "truck"), ("bus", "bus")):
            if key in lowered:
                return cls
        return "car"
    if box_class == "walker":
        return "pedestrian"
    if box_class == "traffic_light":
        return "traffic_light"
    if box_class == "traffic_sign":
        return "traffic_sign"
    if "cone" in type_id:
        return "traffic_cone"
    if "warning" in type_id or "barrier" in type_id or "construction" in type_id:
        return "barrier"
    return IGNORE


#: Bench2Drive scenario names as its data folders spell them -> as the route XML (bench2drive220.xml) spells them
#: (reference/bench2drive.md): the converter records the XML's name, the closed-loop scores group by it.
SCENARIO_ALIASES: dict[str, str] = {"TJunction": "T_Junction", "LaneChange": "SequentialLaneChange"}
