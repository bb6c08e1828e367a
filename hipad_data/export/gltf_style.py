"""Node names, colours and sizes of the 3-D scene export (``hipad-data export-3d``), in one place so that the
README's table and the exporter cannot drift apart (a test compares them).

Colours are RGBA, 0-255. The object colours are nuscenes-devkit's ``utils/color_map.py`` colours of the nuScenes
category each unified class comes from (``vehicle.car`` for ``car``, ``human.pedestrian.adult`` for
``pedestrian``, ``static.other`` for ``ignore``, ``vehicle.ego`` for the ego box); the two traffic-control classes
(CARLA only) and the map layers that are not lidarseg classes have colours of their own.
"""

from __future__ import annotations

RGBA = tuple[int, int, int, int]

#: The scene's root node: every other node hangs below it, in the keyframe's ego frame (x forward, y left, z up,
#: metres). Its matrix is the identity, or the z-up -> y-up rotation of glTF viewers with ``y_up``.
ROOT_NODE = "ego_frame"
#: Group nodes below the root (no geometry of their own).
BOXES_NODE, MAP_NODE, PLAN_NODE, CAMERAS_NODE = "boxes", "map", "plan", "cameras"
#: The ego box's node (a child of the root).
EGO_NODE = "ego"
#: The ego's past positions (a child of ``plan``).
EGO_PAST_NODE = "plan/ego_past"

#: Box colour of each unified class (nuscenes-devkit colour map, see the module docstring).
CATEGORY_RGBA: dict[str, RGBA] = {
    "car": (255, 158, 0, 255),
    "truck": (255, 99, 71, 255),
    "bus": (255, 69, 0, 255),
    "trailer": (255, 140, 0, 255),
    "construction_vehicle": (233, 150, 70, 255),
    "pedestrian": (0, 0, 230, 255),
    "motorcycle": (255, 61, 99, 255),
    "bicycle": (220, 20, 60, 255),
    "traffic_cone": (47, 79, 79, 255),
    "barrier": (112, 128, 144, 255),
    "traffic_light": (255, 215, 0, 255),
    "traffic_sign": (30, 144, 255, 255),
    "ignore": (255, 228, 196, 255),
}
#: A traffic light whose ``agents.extra["state"]`` (Bench2Drive) is one of these takes its colour instead.
LIGHT_STATE_RGBA: dict[str, RGBA] = {"Red": (230, 0, 0, 255), "Yellow": (255, 200, 0, 255),
                                     "Green": (0, 200, 0, 255)}
#: ``vehicle.ego`` of the devkit colour map.
EGO_RGBA: RGBA = (255, 240, 245, 255)

#: Map layer colours by ``MapElements.kind``; polygons are filled (translucent), polylines drawn as lines.
MAP_RGBA: dict[str, RGBA] = {
    "lane_divider": (255, 255, 255, 255),
    "road_divider": (255, 255, 0, 255),
    "lane_line": (255, 255, 255, 255),
    "road_boundary": (255, 0, 0, 255),
    "lane_centerline": (0, 170, 255, 255),
    "ped_crossing": (0, 200, 0, 128),
    "drivable_area": (0, 207, 191, 96),  # flat.driveable_surface of the devkit colour map
    "stop_sign_trigger": (200, 0, 0, 96),
    "traffic_light_trigger": (255, 215, 0, 96),
}
#: Any other kind.
MAP_DEFAULT_RGBA: RGBA = (160, 160, 160, 255)

#: Waypoint colours: ground truth green, predictions red, each granularity its own shade (by position in these
#: tuples, cycling when there are more granularities); the ego's past path grey.
GT_RGBA: tuple[RGBA, ...] = ((0, 200, 0, 255), (0, 140, 70, 255), (120, 220, 0, 255), (0, 100, 0, 255))
PRED_RGBA: tuple[RGBA, ...] = ((230, 0, 0, 255), (200, 0, 120, 255), (255, 110, 0, 255), (140, 0, 0, 255))
EGO_PAST_RGBA: RGBA = (128, 128, 128, 255)
#: Camera frustum lines.
CAMERA_RGBA: RGBA = (255, 0, 255, 255)

#: The ego box: nuScenes' Renault Zoe as the planning protocols define it (length, width; the metrics'
#: ``EGO_LENGTH_M`` / ``EGO_WIDTH_M``, repeated here because export sits below metrics), its height from the
#: Zoe's data sheet; its centre ``EGO_FORWARD_SHIFT_M`` ahead of the ego origin (the rear axle) and half its
#: height above the ground. The same box is drawn for every source.
EGO_SIZE_M: tuple[float, float, float] = (4.084, 1.85, 1.562)
EGO_FORWARD_SHIFT_M = 0.5
#: Radius of a waypoint's sphere and depth of a camera frustum, metres.
WAYPOINT_RADIUS_M = 0.15
FRUSTUM_DEPTH_M = 2.0
#: Seconds of ego past drawn by default.
PAST_S = 3.0


def box_node(category: str, track_id: str) -> str:
    """The node name of one agent box: ``<category>/<track_id>`` (unified class)."""
    return f"{category}/{track_id}"


def map_node(kind: str) -> str:
    """The node name of one map layer: ``map/<kind>``."""
    return f"map/{kind}"


def plan_node(key: str) -> str:
    """The node name of one waypoint path: ``plan/<key>``, key ``gt/<granularity>`` or ``pred/<granularity>``;
    waypoint ``i``'s sphere is ``plan/<key>/<i>``."""
    return f"plan/{key}"


def camera_node(name: str) -> str:
    """The node name of one camera's frustum: ``cameras/<name>``."""
    return f"cameras/{name}"


def plan_rgba(key: str, index: int) -> RGBA:
    """Colour of plan ``key`` (``gt/...`` or ``pred/...``), the ``index``-th of its kind."""
    palette = PRED_RGBA if key.startswith("pred/") else GT_RGBA
    return palette[index % len(palette)]
